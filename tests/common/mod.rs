//! Shared helpers for the integration tests.
#![allow(dead_code)]

use drillsim::case::{Case, parse_case};
use drillsim::model::Model;
use std::path::PathBuf;

/// Path of a file in `examples/qiu-yang-2013/`.
pub fn example_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("examples/qiu-yang-2013")
        .join(name)
}

/// Text of an example case.
pub fn example_text(name: &str) -> String {
    std::fs::read_to_string(example_path(name)).expect("example exists")
}

/// A parsed example case.
pub fn example_case(name: &str) -> Case {
    parse_case(name, &example_text(name))
        .expect("example parses")
        .0
}

/// The model of an example case.
pub fn example_model(name: &str) -> Model {
    Model::new(&example_case(name)).expect("model builds")
}
