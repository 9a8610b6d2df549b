//! Design time per strategy, beside cvxpy + Clarabel on the same exported problems.
//!
//! `cargo bench -p ftc-gateway --bench design` (needs the Python peers of scripts/setup).
//! For every (plant, strategy): the median wall time of the whole Rust design over 5 runs
//! (assembly, every solve, recovery, certificate), the Rust time of its LMI solves alone
//! (assembly + Clarabel), and cvxpy + Clarabel's `prob.solve` time on the same problems
//! exported to the neutral JSON form (scripts/peers/solve_lmi.py), with the ratio. Random
//! plants have 4, 8, 16 and 24 states (seed 100 + n, or the next designable seed, see
//! `designable_random_plant`); the iterative strategy is capped at 3 iterations on
//! them (a full run is hundreds of solves). A solve cvxpy fails on (status other than
//! optimal / optimal_inaccurate, e.g. Clarabel's InsufficientProgress raised as SolverError)
//! still counts with the time of its failed attempt, and the row says how many failed.
//! `FTC_BENCH_ONLY=<strategy>` (as in strategies_ch57), `<plant>` or `<plant>/<strategy>`
//! keeps only the matching rows. Results: docs/benchmarks.md.

use ftc_gateway::design::{design, Design, DesignOptions, Strategy};
use ftc_gateway::lmi::testbed::random_design_plant;
use plants::design::DesignModel;
use plants::models::builtin;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// The bench's random plant with `n` states: seed 100 + n, or, if (2.27) cannot be
/// designed for it (seed 104: an unstable pair nearly uncontrollable from the one input,
/// infeasible for every γ, see docs/benchmarks.md), the first of 200 + n, 300 + n, … whose
/// nominal design succeeds. Each seed passed over is printed with the reason.
fn designable_random_plant(n: usize) -> DesignModel {
    let mut opts = DesignOptions::default();
    opts.iterative.max_iterations = 3;
    for k in 1..=10u64 {
        let seed = 100 * k + n as u64;
        let dm = random_design_plant(n, seed);
        match design(&dm, "random", Strategy::Nominal, &opts) {
            Ok(_) => {
                if k > 1 {
                    println!("random-{n}: seed {seed}");
                }
                return dm;
            }
            Err(e) => println!(
                "random-{n}: seed {seed} passed over (nominal design: {})",
                e.to_string().chars().take(120).collect::<String>()
            ),
        }
    }
    panic!("no designable random plant with {n} states in 10 seeds");
}

fn main() {
    // `cargo bench` passes --bench; run only when invoked as a benchmark.
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = std::env::var_os("FTC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(".venv/bin/python"));
    let dir = std::env::temp_dir().join(format!("ftc-bench-design-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut rows = Vec::new();
    let mut plants: Vec<(String, DesignModel)> =
        ["motivating", "aircraft", "dc-motor", "helicopter"]
            .iter()
            .map(|p| (p.to_string(), builtin(p).unwrap().design_model()))
            .collect();
    let only = std::env::var("FTC_BENCH_ONLY").ok();
    for n in [4, 8, 16, 24] {
        let name = format!("random-{n}");
        // (picking the seed designs the plant: only for rows the filter keeps)
        let kept = only.as_deref().is_none_or(|o| {
            o == name || o.starts_with(&format!("{name}/")) || Strategy::parse(o).is_some()
        });
        if !kept {
            continue;
        }
        plants.push((name, designable_random_plant(n)));
    }
    for (name, dm) in &plants {
        for s in [
            Strategy::Nominal,
            Strategy::Separated,
            Strategy::Sequential,
            Strategy::Iterative,
        ] {
            if let Some(o) = &only {
                if ![
                    s.name().to_string(),
                    name.clone(),
                    format!("{name}/{}", s.name()),
                ]
                .contains(o)
                {
                    continue;
                }
            }
            let mut opts = DesignOptions::default();
            if name.starts_with("random") {
                opts.iterative.max_iterations = 3;
            }
            let runs = if dm.n() >= 16 { 1 } else { 5 };
            let mut times = Vec::new();
            let mut last: Option<Design> = None;
            let mut failed = None;
            for _ in 0..runs {
                let t0 = Instant::now();
                match design(dm, name, s, &opts) {
                    Ok(d) => last = Some(d),
                    Err(e) => {
                        failed = Some(e.to_string());
                        break;
                    }
                }
                times.push(t0.elapsed().as_secs_f64());
            }
            let Some(d) = last else {
                println!(
                    "{name:12} {s:11} design failed: {}",
                    failed
                        .unwrap_or_default()
                        .chars()
                        .take(90)
                        .collect::<String>()
                );
                continue;
            };
            let rust_solves: f64 = d
                .problems
                .iter()
                .map(|p| p.info.solve_time_s + p.info.build_time_s)
                .sum();
            let files: Vec<PathBuf> = d
                .problems
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let f = dir.join(format!("{name}-{s}-{i:03}.json"));
                    std::fs::write(&f, p.problem.to_json()).unwrap();
                    f
                })
                .collect();
            let out = dir.join(format!("{name}-{s}-result.json"));
            let status = Command::new(&python)
                .arg(root.join("scripts/peers/solve_lmi.py"))
                .args(["--solvers", "CLARABEL", "--out"])
                .arg(&out)
                .args(&files)
                .env("OPENBLAS_NUM_THREADS", "1")
                .output();
            // (sum of cvxpy solve times, failed solves); NaN if the script failed or a time
            // is missing.
            let (cvx, cvx_failed): (f64, usize) = match status {
                Ok(o) if o.status.success() => {
                    let v: serde_json::Value =
                        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
                    let r: Vec<&serde_json::Value> = v
                        .as_object()
                        .unwrap()
                        .values()
                        .map(|r| &r["CLARABEL"])
                        .collect();
                    let failed = r
                        .iter()
                        .filter(|c| {
                            !matches!(c["status"].as_str(), Some("optimal" | "optimal_inaccurate"))
                        })
                        .count();
                    let t = r
                        .iter()
                        .map(|c| c["solve_time_s"].as_f64().unwrap_or(f64::NAN))
                        .sum();
                    (t, failed)
                }
                Ok(o) => {
                    eprintln!(
                        "{name} {s}: solve_lmi.py failed: {}",
                        String::from_utf8_lossy(&o.stderr)
                    );
                    (f64::NAN, 0)
                }
                Err(e) => {
                    eprintln!("{name} {s}: cannot run {}: {e}", python.display());
                    (f64::NAN, 0)
                }
            };
            let failed = if cvx_failed > 0 {
                format!(" ({cvx_failed} failed)")
            } else {
                String::new()
            };
            let row = format!(
                "| {name} | {s} | {} | {} | {:.1} | {:.1} | {:.1}{failed} | {:.1}× |",
                dm.n(),
                d.problems.len(),
                1e3 * median(times),
                1e3 * rust_solves,
                1e3 * cvx,
                cvx / rust_solves
            );
            println!("{row}");
            rows.push(row);
        }
    }
    println!("\n| plant | strategy | n | LMI solves | Rust design (median, ms) | Rust LMIs (ms) | cvxpy+Clarabel same LMIs (ms) | cvxpy / Rust |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in rows {
        println!("{r}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
