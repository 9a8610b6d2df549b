//! Shared helpers of the gateway's integration tests (ripgrep's `tests/util.rs` pattern):
//! the Python peer interpreter, scratch directories, running a peer script.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// One at a time: the cross-process tests that start two or three processes exchanging a
/// frame per period take this lock. On the 2-core reference machine, running them in
/// parallel makes the scheduler, not the code, decide the timing-sensitive counts (the
/// MAVLink monitor mode's stale-baseline count went from < 200 alone to 2 000–12 000 in
/// parallel; the CAN controller-silence timeout is 200 ms of wall time).
pub(crate) fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// The repository root.
pub(crate) fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("gateway/ has a parent")
        .to_path_buf()
}

/// `$FTC_PYTHON` or `<repo>/.venv/bin/python`; panics (the test fails) when missing — peer
/// tests are required, never skipped.
pub(crate) fn python() -> PathBuf {
    let p = std::env::var_os("FTC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    assert!(
        p.exists(),
        "peer interpreter not found at {} — run scripts/setup (or set FTC_PYTHON); peer tests are never skipped",
        p.display()
    );
    p
}

/// A fresh scratch directory.
pub(crate) fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ftc-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Run `scripts/peers/<script>` with `args`; panics with its output on failure.
pub(crate) fn run_peer(script: &str, args: &[&Path]) {
    let script = repo_root().join("scripts/peers").join(script);
    let out = Command::new(python())
        .arg(&script)
        .args(args)
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("OMP_NUM_THREADS", "1")
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", script.display()));
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}\n{}",
        script.display(),
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// |a − b| / max(|a|, |b|, 1e-12).
pub(crate) fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-12)
}
