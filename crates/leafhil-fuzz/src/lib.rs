//! leafhil's fuzz targets, one per parser that takes bytes from outside: DBC text, candump and
//! ASC lines, BLF, RPC-III, CSV traces, five kinds of TOML config (model, HIL set-up, load case,
//! plant, fault scenario), a record's `meta.json`, XCP packets from the network, CAN frames
//! through the DBC map and its E2E check, and netlink replies.
//!
//! Owns the entry points (each takes the fuzzer's bytes and must return, never panic or hang,
//! whatever they are) and the structure-aware generators ([`structured`]) where plain bytes
//! cannot get past a checksum, a header or a length: a BLF container built around arbitrary
//! frames, XCP packets with their lengths and counters right, CAN frames the rig's map encoded
//! with their alive counters and CRCs, netlink messages with aligned attributes. It is used by
//! `fuzz/` (`cargo fuzz`, libFuzzer, nightly) and by the stable tests that replay every
//! checked-in corpus file (`tests/suite/fuzz_corpus.rs`) and run the seeded mutation campaign
//! (`tests/suite/fuzz.rs`). It must not write into the source tree: a target that needs a file
//! writes it under the system's temporary directory.

pub mod structured;
pub mod text;

use std::path::PathBuf;

/// A target: its bytes in, nothing out; it panics only on a real defect (an assertion of a
/// property the parser promises, or a bug the parser hit).
pub type Target = fn(&[u8]);

/// Every target by its name: the name of its `fuzz/fuzz_targets/<name>.rs` and of its corpus
/// folder `fuzz/corpus/<name>/`.
pub const TARGETS: [(&str, Target); 15] = [
    ("config_model", text::config_model),
    ("config_hil", text::config_hil),
    ("config_loadcase", text::config_loadcase),
    ("config_plant", text::config_plant),
    ("config_faults", text::config_faults),
    ("dbc", text::dbc),
    ("candump", text::candump),
    ("asc", text::asc),
    ("csv_trace", text::csv_trace),
    ("record_meta", text::record_meta),
    ("blf", structured::blf),
    ("rpc3", structured::rpc3),
    ("xcp", structured::xcp),
    ("can_e2e", structured::can_e2e),
    ("netlink", structured::netlink),
];

/// Runs the target `name` on `data`; `false` if there is no such target.
pub fn run(name: &str, data: &[u8]) -> bool {
    match TARGETS.iter().find(|(n, _)| *n == name) {
        Some((_, t)) => {
            t(data);
            true
        }
        None => false,
    }
}

/// Runs `job` on a worker thread: `Err` with the panic's message if it panicked, or if it
/// did not finish within 20 s (a hang). What the stable tests run each input under.
pub fn guarded(job: impl FnOnce() + Send + 'static) -> Result<(), String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(job));
        let _ = tx.send(r.map_err(|p| {
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        }));
    });
    match rx.recv_timeout(std::time::Duration::from_secs(20)) {
        Ok(Ok(())) => Ok(()),
        Ok(Err(msg)) => Err(format!("panicked: {msg}")),
        Err(_) => Err("did not finish within 20 s (a hang)".into()),
    }
}

/// The repository's root (where `config/` and `dbc/` are), wherever the fuzzer runs from.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A file of the repository, read once per process.
pub(crate) fn repo_text(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_default()
}

/// A scratch folder of this process under the system's temporary directory.
pub(crate) fn scratch(what: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("leafhil-fuzz-{what}-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&d);
    d
}
