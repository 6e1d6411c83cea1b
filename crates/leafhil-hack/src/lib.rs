//! No code: cargo-hakari's "workspace hack". Every crate of the workspace depends on it, and
//! it names each dependency two of their builds would otherwise compile with different
//! features, with the union of those features. So the binary's release build and the Python
//! wheel's (`-p leafhil-py`), clippy's check and rustdoc's of the libraries compile each
//! dependency once, with one feature set, and share it: without it the wheel compiled 74 of
//! its 214 units again and `cargo doc` 53 of 191.
//!
//! Generated: after a dependency changes, `cargo hakari generate` rewrites its `Cargo.toml`
//! (a new crate of the workspace also needs `cargo hakari manage-deps`). The Python
//! extension's own crates (pyo3 and its parts) are left out by `.config/hakari.toml`: here
//! every crate would build them.
