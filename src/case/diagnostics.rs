//! Reading a case file and reporting what is wrong with it, pointing into the file.
//!
//! [`parse_case`] deserializes the TOML (syntax, unknown keys, wrong types and missing keys are
//! refused by `toml` with a span) and then runs [`validate::validate`] (the rules of docs/model.md §2–§12);
//! every broken rule becomes a [`Problem`] located in the text by its key path. A [`CaseError`] is a
//! [`miette::Diagnostic`]: rendered by miette it shows the file with a label at each offending value,
//! and its plain `Display` names each field, its value, the rule and the line, so the message is
//! useful without fancy rendering too. Checks made later (for instance the solver finding the time
//! step past the integrator's stability limit, docs/model.md §12.1) report the same way through
//! [`CaseSource::error_at`].

use super::Case;
use super::validate::{self, PathSeg, Violation, display_path};
use miette::{Diagnostic, LabeledSpan, NamedSource};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml_edit::{Document, Item};

/// The text of a case file and the name it is reported under (usually its path).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CaseSource {
    /// Name shown in messages (file path, or a built-in case name).
    pub name: String,
    /// The TOML text.
    pub text: String,
}

/// One thing wrong with a case, located in its file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Dotted key path of the offending value, e.g. `sections[1].inner_diameter_m`; `None` for a
    /// TOML syntax error that no key can be blamed for.
    pub field: Option<String>,
    /// The offending value as text; `None` when there is none (a missing key).
    pub value: Option<String>,
    /// The rule that is broken, e.g. `must be > 0`.
    pub rule: String,
    /// Byte range in the file (the value, or the nearest enclosing table that exists).
    pub span: Option<Range<usize>>,
    /// 1-based line of `span`'s start.
    pub line: Option<usize>,
    /// 1-based column (in characters) of `span`'s start.
    pub column: Option<usize>,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.field, &self.value) {
            (Some(field), Some(value)) => write!(f, "`{field}` = {value}")?,
            (Some(field), None) => write!(f, "`{field}`")?,
            (None, Some(value)) => write!(f, "{value}")?,
            (None, None) => write!(f, "invalid TOML")?,
        }
        match (self.line, self.column) {
            (Some(line), Some(col)) => write!(f, " at line {line}, column {col}")?,
            (Some(line), None) => write!(f, " at line {line}")?,
            _ => {}
        }
        write!(f, ": {}", self.rule)
    }
}

/// Why a case could not be loaded.
#[derive(Debug, thiserror::Error, Diagnostic)]
pub enum CaseError {
    /// The case file could not be read.
    #[error("cannot read case file `{}`: {source}", path.display())]
    #[diagnostic(
        code(drillsim::case::io),
        help("check the path and the file's permissions")
    )]
    Io {
        /// The path that was tried.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The case file is larger than [`MAX_CASE_BYTES`].
    #[error(
        "case file `{}` is too large: more than {} bytes (a case file may hold at most {} MiB)",
        path.display(), MAX_CASE_BYTES, MAX_CASE_BYTES >> 20
    )]
    #[diagnostic(
        code(drillsim::case::too_large),
        help("a case is a short TOML text; check that the path names the case file")
    )]
    TooLarge {
        /// The path that was read.
        path: PathBuf,
    },
    /// The case file is not UTF-8 text.
    #[error(
        "case file `{}` is not UTF-8 text: byte {byte:#04x} at byte offset {offset} (line {line}) \
         does not start a valid UTF-8 character",
        path.display()
    )]
    #[diagnostic(
        code(drillsim::case::not_utf8),
        help("save the case as UTF-8 text (TOML files are UTF-8)")
    )]
    NotUtf8 {
        /// The path that was read.
        path: PathBuf,
        /// 0-based byte offset of the first invalid byte.
        offset: usize,
        /// The byte found there.
        byte: u8,
        /// 1-based line of that byte.
        line: usize,
    },
    /// The case text is not a valid case: one or more [`Problem`]s; the first
    /// [`MAX_REPORTED_PROBLEMS`] are located and reported, the rest counted.
    #[error("{}", invalid_message(.source_code.name(), .problems, *.unreported))]
    #[diagnostic(code(drillsim::case::invalid))]
    Invalid {
        /// The case text and its name (its path), for rendering.
        #[source_code]
        source_code: NamedSource<String>,
        /// The problems found (at most [`MAX_REPORTED_PROBLEMS`]).
        problems: Vec<Problem>,
        /// How many more problems were found and not reported.
        unreported: usize,
        /// One label per located problem.
        #[label(collection)]
        labels: Vec<LabeledSpan>,
    },
}

impl CaseError {
    /// The problems found in the case text (empty for an I/O error).
    pub fn problems(&self) -> &[Problem] {
        match self {
            CaseError::Invalid { problems, .. } => problems,
            _ => &[],
        }
    }
}

/// A case file is read up to this size [bytes] (16 MiB); a larger one is refused.
pub const MAX_CASE_BYTES: usize = 16 << 20;

/// At most this many problems of one case are located and listed; the rest are counted. This
/// bounds the cost of the report (each located problem is a walk through the text).
pub const MAX_REPORTED_PROBLEMS: usize = 50;

/// The `Display` text of [`CaseError::Invalid`]: one line for one problem, a list for several.
fn invalid_message(name: &str, problems: &[Problem], unreported: usize) -> String {
    let mut s = match problems {
        [] => format!("case `{name}` is invalid"),
        [one] if unreported == 0 => format!("case `{name}` is invalid: {one}"),
        many => {
            let mut s = format!("case `{name}` has {} problems:", many.len() + unreported);
            for p in many {
                s.push_str("\n  - ");
                s.push_str(&p.to_string());
            }
            s
        }
    };
    if unreported > 0 {
        s.push_str(&format!(
            "\n  … and {unreported} more (only the first {MAX_REPORTED_PROBLEMS} are listed)"
        ));
    }
    s
}

impl CaseSource {
    /// A source named `name` (shown in messages) with the TOML `text`.
    pub fn new(name: impl Into<String>, text: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            text: text.into(),
        }
    }

    /// Byte range of the value at `path` in the text; if that key is absent, the range of the
    /// nearest enclosing table or entry that is present. `None` if the text is not valid TOML.
    pub fn span_of(&self, path: &[PathSeg]) -> Option<Range<usize>> {
        let doc = parse_document(&self.text)?;
        Some(span_in(doc.as_item(), path))
    }

    /// 1-based line and column (in characters) of byte `offset` in the text.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let bytes = self.text.as_bytes();
        let off = offset.min(bytes.len());
        let before = &bytes[..off];
        let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
        let line_start = before
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |p| p + 1);
        let column = 1 + String::from_utf8_lossy(&before[line_start..])
            .chars()
            .count();
        (line, column)
    }

    /// An error about the value at `path` (reported as `field`), e.g. a time step past the
    /// integrator's stability limit found by the solver: `error_at(&[Key("simulation"),
    /// Key("dt_s")], "simulation.dt_s", "0.001".into(), "must be < 2.589e-4 s …".into())`.
    pub fn error_at(
        &self,
        path: &[PathSeg],
        field: &str,
        value: String,
        rule: String,
    ) -> CaseError {
        let span = self.span_of(path);
        let problem = self.problem(Some(field.to_owned()), Some(value), rule, span);
        self.invalid(vec![problem])
    }

    /// An error listing the violations, each located by its key path (the first
    /// [`MAX_REPORTED_PROBLEMS`]; the others are counted).
    pub fn error_for(&self, violations: &[Violation]) -> CaseError {
        let doc = parse_document(&self.text);
        let unreported = violations.len().saturating_sub(MAX_REPORTED_PROBLEMS);
        let problems = violations
            .iter()
            .take(MAX_REPORTED_PROBLEMS)
            .map(|v| {
                let span = doc.as_ref().map(|d| span_in(d.as_item(), &v.path));
                self.problem(
                    Some(display_path(&v.path)),
                    Some(v.value.clone()),
                    v.rule.clone(),
                    span,
                )
            })
            .collect();
        self.invalid_with(problems, unreported)
    }

    /// Turns a `toml` deserialization error (syntax, unknown key, wrong type, missing key) into a
    /// located error, naming the key the span belongs to.
    pub fn toml_error(&self, err: &toml::de::Error) -> CaseError {
        let mut message = err.message().trim().to_owned();
        if let Some(suggestion) = did_you_mean(&message) {
            message.push_str(&format!("; did you mean `{suggestion}`?"));
        }
        let span = err.span();
        let doc = parse_document(&self.text);
        let (field, value, rule) = match (&doc, &span) {
            (None, _) => (None, None, message),
            (Some(_), None) => (None, None, message),
            (Some(doc), Some(span)) => {
                let mut path = Vec::new();
                let hit = locate(doc.as_item(), span, &mut path);
                if let Some(missing) = missing_field_name(&message) {
                    // `toml` points at the table that lacks the key.
                    let mut p = path.clone();
                    p.push(PathSeg::key(missing));
                    let field = match hit {
                        Some(_) => display_path(&p),
                        None => missing.to_owned(),
                    };
                    (Some(field), None, format!("is required ({message})"))
                } else {
                    match hit {
                        Some(Hit::Key) => {
                            let value_span = span_in(doc.as_item(), &path);
                            let value = doc
                                .as_item()
                                .get_path(&path)
                                .filter(|item| item.is_value())
                                .and_then(|_| self.excerpt(&value_span));
                            (Some(display_path(&path)), value, message)
                        }
                        Some(Hit::Item) => (Some(display_path(&path)), self.excerpt(span), message),
                        None => (None, self.excerpt(span), message),
                    }
                }
            }
        };
        let field = field.filter(|f| !f.is_empty());
        let problem = self.problem(field, value, rule, span);
        self.invalid(vec![problem])
    }

    /// The text in `span`, on one line and shortened if long.
    fn excerpt(&self, span: &Range<usize>) -> Option<String> {
        const MAX_CHARS: usize = 60;
        let raw = self.text.get(span.clone())?.trim();
        if raw.is_empty() {
            return None;
        }
        let one_line = raw.split_whitespace().collect::<Vec<_>>().join(" ");
        if one_line.chars().count() > MAX_CHARS {
            let short: String = one_line.chars().take(MAX_CHARS).collect();
            Some(format!("{short}…"))
        } else {
            Some(one_line)
        }
    }

    fn problem(
        &self,
        field: Option<String>,
        value: Option<String>,
        rule: String,
        span: Option<Range<usize>>,
    ) -> Problem {
        let (line, column) = match &span {
            Some(s) => {
                let (l, c) = self.line_col(s.start);
                (Some(l), Some(c))
            }
            None => (None, None),
        };
        Problem {
            field,
            value,
            rule,
            span,
            line,
            column,
        }
    }

    fn invalid(&self, problems: Vec<Problem>) -> CaseError {
        self.invalid_with(problems, 0)
    }

    fn invalid_with(&self, problems: Vec<Problem>, unreported: usize) -> CaseError {
        let labels = problems
            .iter()
            .filter_map(|p| {
                let span = p.span.clone()?;
                Some(LabeledSpan::new_with_span(Some(p.rule.clone()), span))
            })
            .collect();
        CaseError::Invalid {
            source_code: NamedSource::new(self.name.clone(), self.text.clone())
                .with_language("toml"),
            problems,
            unreported,
            labels,
        }
    }
}

/// The text parsed for locating keys. `toml_edit` refuses integers beyond `i64` that `toml`
/// reads into unsigned fields (`elements = 18446744073709551615`); such literals are replaced by a
/// float of the same length first, so every span stays where it was.
fn parse_document(text: &str) -> Option<Document<String>> {
    if let Ok(doc) = Document::parse(text.to_owned()) {
        return Some(doc);
    }
    // Spans then refer to the sanitized text, which has the original's length and layout.
    Document::parse(widen_big_integers(text)?).ok()
}

/// `text` with each decimal integer literal beyond `i64::MAX` replaced by `1.000…` of the same
/// length; `None` if there is none.
fn widen_big_integers(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut out = bytes.to_vec();
    let mut changed = false;
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i].is_ascii_digit() && (i == 0 || !is_word(bytes[i - 1])) {
            let start = i;
            while i < bytes.len() && (bytes[i].is_ascii_digit() || bytes[i] == b'_') {
                i += 1;
            }
            let followed = i < bytes.len() && (is_word(bytes[i]) || bytes[i] == b'.');
            let digits: String = text[start..i].chars().filter(|c| *c != '_').collect();
            let big = digits.len() >= 19 && digits.parse::<i64>().is_err();
            if big && !followed && i - start >= 2 {
                out[start] = b'1';
                out[start + 1] = b'.';
                for b in &mut out[start + 2..i] {
                    *b = b'0';
                }
                changed = true;
            }
        } else {
            i += 1;
        }
    }
    if !changed {
        return None;
    }
    String::from_utf8(out).ok()
}

fn is_word(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_' || b == b'.' || b == b'-' || b == b'+'
}

/// Walking a toml_edit item by a key path.
trait GetPath {
    fn get_path(&self, path: &[PathSeg]) -> Option<&Item>;
}

impl GetPath for Item {
    fn get_path(&self, path: &[PathSeg]) -> Option<&Item> {
        path.iter().try_fold(self, |item, seg| match seg {
            PathSeg::Key(k) => item.get(k.as_str()),
            PathSeg::Index(i) => item.get(*i),
        })
    }
}

/// Span of the item at `path`, or of its nearest ancestor that has one (the root has `0..0`).
fn span_in(root: &Item, path: &[PathSeg]) -> Range<usize> {
    let mut best = root.span().unwrap_or(0..0);
    let mut item = root;
    for seg in path {
        let next = match seg {
            PathSeg::Key(k) => item.get(k.as_str()),
            PathSeg::Index(i) => item.get(*i),
        };
        match next {
            Some(n) => {
                item = n;
                if let Some(s) = n.span() {
                    best = s;
                }
            }
            None => break,
        }
    }
    best
}

/// What a span found by [`locate`] belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hit {
    /// The key of the entry at the path.
    Key,
    /// The value (or table header) at the path.
    Item,
}

/// Finds the key path whose key or value has exactly `span`; `path` holds it on success.
fn locate(item: &Item, span: &Range<usize>, path: &mut Vec<PathSeg>) -> Option<Hit> {
    if item.span().as_ref() == Some(span) {
        return Some(Hit::Item);
    }
    if let Some(table) = item.as_table_like() {
        for (k, child) in table.iter() {
            path.push(PathSeg::key(k));
            if table.key(k).and_then(|key| key.span()).as_ref() == Some(span) {
                return Some(Hit::Key);
            }
            if let Some(hit) = locate(child, span, path) {
                return Some(hit);
            }
            path.pop();
        }
    } else if item.is_array() || item.is_array_of_tables() {
        let mut i = 0;
        while let Some(child) = item.get(i) {
            path.push(PathSeg::Index(i));
            if let Some(hit) = locate(child, span, path) {
                return Some(hit);
            }
            path.pop();
            i += 1;
        }
    }
    None
}

/// The closest accepted name for serde's "unknown field `x`, expected one of `a`, `b`, …" (and
/// "unknown variant …") messages: the accepted name at the smallest Damerau–Levenshtein distance
/// (ties: the first listed), if that distance is at most a third of its length (at least 1), so
/// that only a plausible misspelling gets a suggestion.
pub fn did_you_mean(message: &str) -> Option<&str> {
    let rest = message
        .strip_prefix("unknown field `")
        .or_else(|| message.strip_prefix("unknown variant `"))?;
    let end = rest.find('`')?;
    let name = &rest[..end];
    let (_, expected) = rest[end + 1..].split_once("expected")?;
    let candidates: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
    closest_name(name, &candidates)
}

/// The name of `candidates` closest to `name` (see [`did_you_mean`]), if close enough.
pub fn closest_name<'a>(name: &str, candidates: &[&'a str]) -> Option<&'a str> {
    let mut best: Option<(usize, &'a str)> = None;
    for &c in candidates {
        let d = strsim::damerau_levenshtein(name, c);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, c));
        }
    }
    let (d, c) = best?;
    (d >= 1 && d <= (c.chars().count() / 3).max(1)).then_some(c)
}

/// The key named in serde's "missing field `x`" message.
fn missing_field_name(message: &str) -> Option<&str> {
    let rest = message.strip_prefix("missing field `")?;
    let end = rest.find('`')?;
    Some(&rest[..end])
}

/// Parses and validates a case (docs/model.md §15 lists every value a case holds).
///
/// `name` is shown in messages (a path, or a built-in case name). On success the [`CaseSource`] is
/// returned too, so that later checks can point into the same text ([`CaseSource::error_at`]).
// The error carries the whole text for rendering; it is made once per refused case.
#[allow(clippy::result_large_err)]
pub fn parse_case(name: &str, text: &str) -> Result<(Case, CaseSource), CaseError> {
    let source = CaseSource::new(name, text);
    let mut case: Case = toml::from_str(text).map_err(|e| source.toml_error(&e))?;
    let mut violations = validate::validate(&case);
    if violations.is_empty() {
        // Uncertain values (docs/model.md §20): paths, distributions, the case at their centres.
        violations = super::uncertain::check_in_text(&case, text);
    }
    if violations.is_empty() {
        // Speeds in rpm and loads as WOB become ω_d and r_h (docs/model.md §11).
        validate::resolve_set_points(&mut case);
        Ok((case, source))
    } else {
        Err(source.error_for(&violations))
    }
}

/// Reads the text of the case file at `path`: at most [`MAX_CASE_BYTES`] bytes (so that a device
/// or a huge file is refused instead of filling memory), which must be UTF-8.
// The error carries the whole text for rendering; it is made once per refused case.
#[allow(clippy::result_large_err)]
pub fn read_case_text(path: &Path) -> Result<String, CaseError> {
    use std::io::Read;
    let io = |source| CaseError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    file.take(MAX_CASE_BYTES as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() > MAX_CASE_BYTES {
        return Err(CaseError::TooLarge {
            path: path.to_path_buf(),
        });
    }
    String::from_utf8(bytes).map_err(|e| {
        let offset = e.utf8_error().valid_up_to();
        let bytes = e.as_bytes();
        CaseError::NotUtf8 {
            path: path.to_path_buf(),
            offset,
            byte: bytes[offset],
            line: 1 + bytes[..offset].iter().filter(|&&b| b == b'\n').count(),
        }
    })
}

/// Reads, parses and validates the case file at `path` (see [`read_case_text`], [`parse_case`]).
// The error carries the whole text for rendering; it is made once per refused case.
#[allow(clippy::result_large_err)]
pub fn load_case_file(path: &Path) -> Result<(Case, CaseSource), CaseError> {
    let text = read_case_text(path)?;
    parse_case(&path.display().to_string(), &text)
}
