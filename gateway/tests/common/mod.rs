//! Shared helpers of the gateway's integration tests (ripgrep's `tests/util.rs` pattern):
//! the Python peer interpreter, scratch directories, running a peer script.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub(crate) mod procs;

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

/// A fresh scratch directory, `$TMPDIR/ftc-test-<pid>-<name>`. It stays after the test
/// (to inspect a failure); the ones of earlier runs of the same test whose process is gone
/// are removed here, so repeated runs do not fill the disk (a day of runs had left ~10 GB
/// of recordings and logs).
pub(crate) fn scratch(name: &str) -> PathBuf {
    let tmp = std::env::temp_dir();
    let suffix = format!("-{name}");
    if let Ok(entries) = std::fs::read_dir(&tmp) {
        for e in entries.flatten() {
            let f = e.file_name();
            let Some(pid) = f
                .to_str()
                .and_then(|f| f.strip_prefix("ftc-test-"))
                .and_then(|f| f.strip_suffix(&suffix))
                .and_then(|p| p.parse::<u32>().ok())
            else {
                continue;
            };
            if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let dir = tmp.join(format!("ftc-test-{}{suffix}", std::process::id()));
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

/// One problem for the cvxpy peer: our objective and how closely the peer must agree.
pub(crate) struct PeerCase {
    /// Name (also the JSON file's stem and the key of the peer's result).
    pub name: String,
    /// The Rust objective.
    pub ours: f64,
    /// Relative tolerance.
    pub tol: f64,
    /// A regularisation stage (flat optimum that only conditions the gains): a Rust point
    /// better than the peer's (`Some(maximise)`) is no disagreement.
    pub one_sided: Option<bool>,
    /// Objectives both within 5e-4 of each other below 1e-2 (a γ at its floor) agree.
    pub absolute_floor: bool,
}

/// Problems exported to `scripts/peers/solve_lmi.py` (cvxpy + CLARABEL) and compared with
/// the Rust objectives: the driver every "agrees with cvxpy" test shares.
pub(crate) struct PeerCheck {
    dir: PathBuf,
    files: Vec<PathBuf>,
    /// The problems so far.
    pub cases: Vec<PeerCase>,
}

/// What a [`PeerCheck`] measured (it panicked if anything disagreed).
pub(crate) struct PeerReport {
    /// Problems compared.
    pub checked: usize,
    /// Of those, the ones with a tolerance below 1e-3.
    pub tight: usize,
    /// The largest relative difference among the tight ones, and where.
    pub worst_tight: (f64, String),
    /// The peer's result file (per problem and solver: status, objective, x, min_slack).
    pub results: serde_json::Value,
}

impl PeerCheck {
    /// A check writing into a fresh scratch directory `name`.
    pub(crate) fn new(name: &str) -> Self {
        PeerCheck {
            dir: scratch(name),
            files: Vec::new(),
            cases: Vec::new(),
        }
    }

    /// One problem (its neutral JSON) with our objective and tolerance.
    pub(crate) fn problem(&mut self, name: String, json: &str, ours: f64, tol: f64) {
        let path = self.dir.join(format!("{name}.json"));
        std::fs::write(&path, json).unwrap();
        self.files.push(path);
        self.cases.push(PeerCase {
            name,
            ours,
            tol,
            one_sided: None,
            absolute_floor: false,
        });
    }

    /// The first `max` recorded solves of a design, named `label-NN`, each with the
    /// tolerance `tol` gives it.
    pub(crate) fn design(
        &mut self,
        label: &str,
        d: &ftc_gateway::design::Design,
        max: usize,
        tol: impl Fn(&ftc_gateway::design::SolvedProblem) -> f64,
    ) {
        for (i, sp) in d.problems.iter().enumerate().take(max) {
            self.problem(
                format!("{label}-{i:02}"),
                &sp.problem.to_json(),
                sp.objective,
                tol(sp),
            );
        }
    }

    /// Solve every problem with the peer and compare; panics listing every disagreement.
    pub(crate) fn run(self) -> PeerReport {
        let out = self.dir.join("result.json");
        let mut args: Vec<&Path> = vec![
            Path::new("--solvers"),
            Path::new("CLARABEL"),
            Path::new("--out"),
            &out,
        ];
        args.extend(self.files.iter().map(|p| p.as_path()));
        run_peer("solve_lmi.py", &args);
        let res: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let mut failures = Vec::new();
        let mut report = PeerReport {
            checked: 0,
            tight: 0,
            worst_tight: (0.0, String::new()),
            results: serde_json::Value::Null,
        };
        for c in &self.cases {
            let r = &res[&c.name]["CLARABEL"];
            let Some(peer) = r["objective"].as_f64() else {
                panic!(
                    "{}: cvxpy/CLARABEL did not solve it ({})",
                    c.name, r["status"]
                );
            };
            let e = rel(c.ours, peer);
            if c.tol < 1e-3 {
                report.tight += 1;
                if e > report.worst_tight.0 {
                    report.worst_tight = (e, c.name.clone());
                }
            }
            let floor = c.absolute_floor
                && c.ours.abs() < 1e-2
                && peer.abs() < 1e-2
                && (c.ours - peer).abs() < 5e-4;
            let better = match c.one_sided {
                Some(true) => c.ours >= peer,
                Some(false) => c.ours <= peer,
                None => false,
            };
            if !(e < c.tol || floor || better) {
                failures.push(format!(
                    "{}: Rust {} vs cvxpy {peer} (rel {e:.2e}, tol {:.0e})",
                    c.name, c.ours, c.tol
                ));
            }
            report.checked += 1;
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
        report.results = res;
        report
    }
}

/// The tolerance rule of the design peer tests: regularisation stages 1e-1 (flat optima
/// that only condition the gains), the rest 1e-4.
pub(crate) fn min_gamma_tol(sp: &ftc_gateway::design::SolvedProblem) -> f64 {
    if sp.step.contains("regularised") {
        1e-1
    } else {
        1e-4
    }
}
