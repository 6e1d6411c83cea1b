//! Empty: a crate needs a build script for cargo to unify its build-dependencies' features.
fn main() {}
