//! `docs/case-format.md` cannot drift from the case parser.
//!
//! Method (generated documentation, checked table):
//! - The file is generated from the key table `drillsim::case::keys::KEYS`; the committed file
//!   must equal [`case_format_markdown`]'s text (`DRILLSIM_UPDATE_DOCS=1 cargo test --release
//!   --test case_format_doc` rewrites it).
//! - The table is checked against the parser itself (the serde derives of `Case`, which
//!   `parse_case` runs before `validate`), level by level, on a fully populated case (the paper
//!   case plus a set-point change, `[noise]` and `[monte_carlo]`):
//!   - **accepted keys**: into every table of the case (top level, `[materials.steel]`,
//!     `[[sections]]` #0, …) a probe key is inserted; the parser's refusal lists every key serde
//!     accepts there ("unknown field `…`, expected one of `a`, `b`, …"), and that set must equal
//!     the documented keys of that table. A field added to or removed from a case struct changes
//!     the parser's list, so it cannot go undocumented (or stay documented after removal);
//!   - **types**: each key takes a value of its documented type and refuses one of a narrower
//!     or different type; for a choice, the parser's list of variants equals the documented one;
//!   - **defaults**: a required key, removed, is reported missing; an optional key with a
//!     documented value gives the same `Case` whether left out or written with that value; any
//!     other optional key can be left out;
//!   - **rules**: `validate` refuses, at that key's path, a value just outside the documented rule
//!     (0 for "> 0", −1 for "≥ 0", n − 1 for "≥ n", each bound of an interval) and `nan` for every
//!     float, and accepts the boundary of "≥ 0".
//!
//! Rules between keys (e.g. `inner_diameter_m` below `outer_diameter_m`) are documented in words
//! and tested in `tests/case_refusals.rs`.

use drillsim::case::keys::{KEYS, KeyDefault, KeyDoc, KeyType, Rule, case_format_markdown};
use drillsim::case::units::Quantity;
use drillsim::case::validate::{display_path, validate};
use drillsim::case::{BUILTIN_CASE_TOML, Case, parse_case};
use std::collections::BTreeSet;
use std::path::PathBuf;
use toml_edit::{DocumentMut, Item, TableLike, Value};

/// The paper case with every optional table present.
fn full_text() -> String {
    format!(
        "{BUILTIN_CASE_TOML}\n\
         [[operation.changes]]\ntime_s = 40.0\ndesired_speed_rad_s = 30.0\nhook_load_ratio = 0.7\n\n\
         [noise]\nintensity = 0.0\n\n[monte_carlo]\nsamples = 100\nseed = 0\n\n\
         [model]\ngeometric_stiffness = \"off\"\n\n[fluid]\ndensity_kg_m3 = 0.0\n\n\
         [[uncertain]]\npath = \"bit.mu0\"\ndistribution = \"truncated-normal\"\nmean = 0.06\n\
         std = 0.01\nlow = 0.02\nhigh = 0.1\n"
    )
}

fn full_doc() -> DocumentMut {
    full_text().parse().expect("full case is TOML")
}

/// The table at a documented table path (`sections[]`, `materials.<name>`, `` for the top),
/// taking entry 0 of arrays and the material `steel`.
fn table_at<'a>(doc: &'a mut DocumentMut, table: &str) -> &'a mut dyn TableLike {
    let mut item: &mut Item = doc.as_item_mut();
    for seg in table.split('.').filter(|s| !s.is_empty()) {
        let (key, array) = match seg.strip_suffix("[]") {
            Some(k) => (k, true),
            None => (seg, false),
        };
        let key = if key == "<name>" { "steel" } else { key };
        item = item
            .get_mut(key)
            .unwrap_or_else(|| panic!("table `{table}`: no `{key}` in the full case"));
        if array {
            item = item
                .get_mut(0)
                .unwrap_or_else(|| panic!("table `{table}`: `{key}` has no entry"));
        }
    }
    item.as_table_like_mut()
        .unwrap_or_else(|| panic!("`{table}` is not a table"))
}

/// The concrete path `validate` reports for a documented key (`sections[0].length_m`).
fn concrete(path: &str) -> String {
    path.replace("<name>", "steel").replace("[]", "[0]")
}

/// The documented table path of a table key's entries.
fn inner_path(k: &KeyDoc) -> String {
    match k.ty {
        KeyType::NamedTables => format!("{}.<name>", k.path),
        KeyType::TableArray => format!("{}[]", k.path),
        _ => k.path.to_owned(),
    }
}

/// Every documented table path, the top level first.
fn table_paths() -> Vec<String> {
    let mut out = vec![String::new()];
    out.extend(KEYS.iter().filter(|k| k.ty.is_table()).map(inner_path));
    out
}

fn deserialize(doc: &DocumentMut) -> Result<Case, String> {
    toml::from_str::<Case>(&doc.to_string()).map_err(|e| e.message().to_owned())
}

/// The backticked names after "expected" in a serde message (`expected one of `a`, `b``).
fn expected_names(message: &str) -> BTreeSet<String> {
    let (_, list) = message
        .split_once("expected")
        .unwrap_or_else(|| panic!("no list in {message:?}"));
    list.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_owned)
        .collect()
}

fn with_value(table: &str, key: &str, literal: &str) -> DocumentMut {
    let mut doc = full_doc();
    let v: Value = literal.parse().expect("literal");
    table_at(&mut doc, table).insert(key, Item::Value(v));
    doc
}

fn without(table: &str, key: &str) -> DocumentMut {
    let mut doc = full_doc();
    table_at(&mut doc, table).remove(key);
    doc
}

fn docs_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/case-format.md")
}

#[test]
fn committed_file_is_the_generated_text() {
    let generated = case_format_markdown();
    if std::env::var_os("DRILLSIM_UPDATE_DOCS").is_some() {
        std::fs::write(docs_path(), &generated).unwrap();
    }
    let committed = std::fs::read_to_string(docs_path()).unwrap_or_default();
    assert!(
        committed == generated,
        "docs/case-format.md differs from src/case/keys.rs; regenerate it with \
         `DRILLSIM_UPDATE_DOCS=1 cargo test --release --test case_format_doc`"
    );
    // Every documented key appears in the file.
    for k in KEYS {
        assert!(
            committed.contains(&format!("| `{}` |", k.path)),
            "{}",
            k.path
        );
    }
}

#[test]
fn the_table_is_well_formed() {
    let paths: BTreeSet<&str> = KEYS.iter().map(|k| k.path).collect();
    assert_eq!(paths.len(), KEYS.len(), "a path is listed twice");
    let tables = table_paths();
    for k in KEYS {
        assert!(
            tables.iter().any(|t| t == k.parent()),
            "`{}` lies under `{}`, which is not a documented table",
            k.path,
            k.parent()
        );
    }
    assert!(
        parse_case("full", &full_text()).is_ok(),
        "the full case is valid"
    );
}

#[test]
fn every_accepted_key_is_documented_and_every_documented_key_accepted() {
    const PROBE: &str = "zz_not_a_key";
    for table in table_paths() {
        if KEYS
            .iter()
            .any(|k| k.path == table && k.ty == KeyType::NamedTables)
        {
            continue; // `[materials]` takes any name; its entries are probed below.
        }
        let doc = with_value(&table, PROBE, "0");
        let message = deserialize(&doc).expect_err("probe refused");
        assert!(
            message.contains(&format!("unknown field `{PROBE}`")),
            "table `{table}`: {message}"
        );
        let accepted = expected_names(&message);
        let documented: BTreeSet<String> = KEYS
            .iter()
            .filter(|k| k.parent() == table)
            .map(|k| k.name().to_owned())
            .collect();
        assert_eq!(
            accepted, documented,
            "table `{table}`: accepted by the parser (left) vs documented (right)"
        );
    }
}

#[test]
fn documented_types_are_the_parsers() {
    for k in KEYS.iter().filter(|k| !k.ty.is_table()) {
        let (table, name) = (k.parent(), k.name());
        let (good, bad): (Vec<&str>, Vec<&str>) = match k.ty {
            KeyType::Float => (vec!["1.5", "2"], vec!["\"text\"", "true"]),
            KeyType::Measure(q) => {
                // A number in SI, or a string with a unit of the quantity; a unit of another
                // quantity, a bare number in a string and text are refused.
                let other = if q == Quantity::Mass { "1 m" } else { "1 kg" };
                let good = format!("\"{}\"", q.example());
                let bad = format!("\"{other}\"");
                for v in ["1.5", "2", good.as_str()] {
                    if let Err(e) = deserialize(&with_value(table, name, v)) {
                        panic!("{} = {v} refused: {e}", k.path);
                    }
                }
                for v in [bad.as_str(), "\"1.5\"", "\"text\"", "true"] {
                    assert!(
                        deserialize(&with_value(table, name, v)).is_err(),
                        "{} = {v} accepted, but it is documented as {:?}",
                        k.path,
                        k.ty
                    );
                }
                (vec![], vec![])
            }
            KeyType::Integer => (vec!["3"], vec!["1.5", "\"3\""]),
            KeyType::Bool => (vec!["true", "false"], vec!["1", "\"true\""]),
            KeyType::String => (vec!["\"x\""], vec!["1", "true"]),
            KeyType::Step => (vec!["1.5", "\"auto\""], vec!["\"soon\"", "true"]),
            KeyType::Choice(names) => {
                let doc = with_value(table, name, "\"zz_not_a_choice\"");
                let message = deserialize(&doc).expect_err("unknown choice refused");
                let listed: BTreeSet<String> = names.iter().map(|s| s.to_string()).collect();
                assert_eq!(expected_names(&message), listed, "{}: {message}", k.path);
                (vec![], vec!["1"])
            }
            _ => unreachable!(),
        };
        for v in good {
            let doc = with_value(table, name, v);
            if let Err(e) = deserialize(&doc) {
                panic!("{} = {v} refused: {e}", k.path);
            }
        }
        for v in bad {
            let doc = with_value(table, name, v);
            assert!(
                deserialize(&doc).is_err(),
                "{} = {v} accepted, but it is documented as {:?}",
                k.path,
                k.ty
            );
        }
        if let KeyType::Choice(names) = k.ty {
            for n in names {
                let doc = with_value(table, name, &format!("\"{n}\""));
                assert!(deserialize(&doc).is_ok(), "{} = {n}", k.path);
            }
        }
    }
}

#[test]
fn documented_defaults_are_the_parsers() {
    for k in KEYS {
        let (table, name) = (k.parent(), k.name());
        let left_out = deserialize(&without(table, name));
        match k.default {
            KeyDefault::Required => {
                let message = left_out.expect_err(k.path);
                assert!(
                    message.contains(&format!("missing field `{name}`")),
                    "{}: {message}",
                    k.path
                );
            }
            KeyDefault::Value(v) => {
                let left_out = left_out.unwrap_or_else(|e| panic!("{} left out: {e}", k.path));
                let written = deserialize(&with_value(table, name, v))
                    .unwrap_or_else(|e| panic!("{} = {v}: {e}", k.path));
                assert_eq!(left_out, written, "{}: default is not {v}", k.path);
            }
            KeyDefault::Absent(_) => {
                if let Err(e) = left_out {
                    panic!("{} is documented as optional: {e}", k.path);
                }
            }
        }
    }
}

/// Violations `validate` reports at `path` for the full case edited by `literal`.
fn violations_at(table: &str, name: &str, literal: &str, path: &str) -> Vec<String> {
    let case = deserialize(&with_value(table, name, literal))
        .unwrap_or_else(|e| panic!("{path} = {literal}: {e}"));
    validate(&case)
        .into_iter()
        .filter(|v| display_path(&v.path) == path)
        .map(|v| v.to_string())
        .collect()
}

#[test]
fn documented_rules_are_enforced() {
    let mut checked = 0;
    for k in KEYS.iter().filter(|k| !k.ty.is_table()) {
        let (table, name, path) = (k.parent(), k.name(), concrete(k.path));
        let refused = |v: &str| {
            let found = violations_at(table, name, v, &path);
            assert!(
                !found.is_empty(),
                "{path} = {v} is accepted, but the rule is {:?}",
                k.rule
            );
        };
        let accepted = |v: &str| {
            let found = violations_at(table, name, v, &path);
            assert!(found.is_empty(), "{path} = {v} refused: {found:?}");
        };
        match k.rule {
            Rule::Any => {}
            Rule::Positive => {
                refused("0");
                refused("-1.0");
            }
            Rule::NonNegative => {
                refused("-1.0");
                accepted("0");
            }
            Rule::AtLeast(n) => {
                refused(&(n - 1).to_string());
                accepted(&n.to_string());
            }
            Rule::Between(a, b) => {
                refused(&format!("{a:?}"));
                refused(&format!("{b:?}"));
                accepted(&format!("{:?}", 0.5 * (a + b)));
            }
        }
        if matches!(k.ty, KeyType::Float | KeyType::Step | KeyType::Measure(_)) {
            refused("nan");
            refused("inf");
        }
        checked += 1;
    }
    assert!(checked > 60, "only {checked} keys checked");
}
