//! The README's opening commands are the contract with a new user: the first runs the built-in
//! case, the second runs the whole test suite on a fresh machine. These checks keep the README and
//! `.ci/run` in step (tests/doc_references.rs checks that the docs point only inside the
//! repository).

use std::path::Path;

fn read(rel: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The commands of the README's first ```sh block.
fn opening_commands() -> Vec<String> {
    let readme = read("README.md");
    let start = readme.find("```sh\n").expect("README has a ```sh block") + 6;
    let end = start + readme[start..].find("```").expect("the block is closed");
    readme[start..end]
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_owned)
        .collect()
}

/// The non-comment, non-blank lines of `.ci/run`.
fn ci_lines() -> Vec<String> {
    read(".ci/run")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_owned)
        .collect()
}

#[test]
fn readme_opens_with_the_run_and_the_test_command() {
    let cmds = opening_commands();
    assert_eq!(
        cmds.len(),
        2,
        "the README opens with exactly two commands: {cmds:?}"
    );
    assert!(
        cmds[0].starts_with("cargo run --release -- run"),
        "the first command runs the built-in case: {}",
        cmds[0]
    );
    // The test command is the script CI runs, so what passes in CI passes for a user.
    assert_eq!(cmds[1], "bash .ci/run");
}

#[test]
fn the_test_command_installs_what_the_tests_need_then_runs_every_binary() {
    let lines = ci_lines();
    // `--no-fail-fast`: without it a failing test binary makes cargo skip the others and the
    // doctests. The Python package's tests (in a virtual environment, on the same build) and the
    // optional-feature suites (the MPI tests of tests/mpi.rs) come after it.
    let cargo = lines
        .iter()
        .position(|l| l == "cargo test --release --no-fail-fast")
        .expect(".ci/run runs every test binary");
    // The benchmarks behind the README's speed numbers are built too.
    assert!(
        lines[cargo + 1..]
            .iter()
            .any(|l| l == "cargo bench --no-run")
    );
    assert!(
        lines[cargo + 1..]
            .iter()
            .any(|l| l.contains("pip install") && l.contains("./python"))
    );
    assert!(
        lines[cargo + 1..]
            .iter()
            .any(|l| l.contains("pytest python/tests"))
    );
    // tests/report_browser.rs needs chromium; a fresh machine has none, so the script installs it
    // when it is missing, before the tests run.
    let install = lines
        .iter()
        .position(|l| l.contains("apt-get install") && l.contains("chromium"))
        .expect(".ci/run installs chromium");
    let check = lines
        .iter()
        .position(|l| l.contains("command -v chromium"))
        .expect(".ci/run checks for chromium first");
    assert!(check < install && install < cargo);
}

#[test]
fn the_library_layout_table_lists_every_public_module() {
    // Every `pub mod` of src/lib.rs appears, in backticks, in the first column of the README's
    // "Library layout" table.
    let readme = read("README.md");
    let start = readme
        .find("## Library layout")
        .expect("README has a Library layout section");
    let section = &readme[start..];
    let end = section[3..].find("\n## ").map_or(section.len(), |e| e + 3);
    let listed: Vec<&str> = section[..end]
        .lines()
        .filter_map(|l| l.strip_prefix("| "))
        .filter_map(|l| l.split(" | ").next())
        .flat_map(|cell| cell.split(", "))
        .filter_map(|m| m.strip_prefix('`').and_then(|m| m.strip_suffix('`')))
        .collect();
    let modules: Vec<String> = read("src/lib.rs")
        .lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod "))
        .map(|m| m.trim_end_matches(';').to_owned())
        .collect();
    assert!(modules.len() > 10, "{modules:?}");
    let missing: Vec<&String> = modules
        .iter()
        .filter(|m| !listed.contains(&m.as_str()))
        .collect();
    assert!(
        missing.is_empty(),
        "README's library layout lacks {missing:?} (listed: {listed:?})"
    );
}
