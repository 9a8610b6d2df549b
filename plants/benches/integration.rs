//! Cost of plant integration steps and of whole simulated runs.
//!
//! `cargo bench -p plants --bench integration`. Targets (issue 2, these 2-core machines):
//! helicopter RK4 step ≤ 100 ns, wind-turbine RK4 step ≤ 1 µs, 60 s helicopter run at
//! 1 kHz ≤ 20 ms. Results are written down in `docs/benchmarks.md`.

use criterion::{criterion_group, criterion_main, Criterion};
use plants::integrate::Rk4;
use plants::models::{helicopter::Helicopter, wind_turbine::WindTurbine};
use plants::plant::Plant;
use plants::scenario::Scenario;
use plants::shape::{ShapeContext, ShapeSpec};
use plants::sim::{scenario_controller, Simulator};
use std::hint::black_box;
use std::path::Path;

fn helicopter_step(c: &mut Criterion) {
    let heli = Helicopter::new();
    let mut rk = Rk4::new(6, 2, 0);
    let mut x = vec![0.3, 0.1, 0.0, 0.0, 0.0, 0.0];
    let u = [5.0, 4.9];
    let mut t = 0.0;
    c.bench_function("helicopter RK4 step (plant only)", |b| {
        b.iter(|| {
            let mut exo = |_t: f64, d: &mut [f64], _f: &mut [f64]| {
                d[0] = 0.0;
                d[1] = 0.0;
            };
            rk.step(&heli, t, 0.001, black_box(&mut x), black_box(&u), &mut exo);
            t += 0.001;
            // Keep the state physical (the bench has no stops or controller).
            if x[0].abs() > 0.5 || x[1].abs() > 0.5 || x[5].abs() > 10.0 {
                x.copy_from_slice(&[0.3, 0.1, 0.0, 0.0, 0.0, 0.0]);
            }
        })
    });
    c.bench_function("helicopter RK4 step (with sinusoidal disturbances)", |b| {
        b.iter(|| {
            let mut exo = |t: f64, d: &mut [f64], _f: &mut [f64]| {
                d[0] = 0.01 * (10.0 * t).sin();
                d[1] = 0.01 * (5.0 * t).sin();
            };
            rk.step(&heli, t, 0.001, black_box(&mut x), black_box(&u), &mut exo);
            t += 0.001;
            // Keep the state physical (the bench has no stops or controller).
            if x[0].abs() > 0.5 || x[1].abs() > 0.5 || x[5].abs() > 10.0 {
                x.copy_from_slice(&[0.3, 0.1, 0.0, 0.0, 0.0, 0.0]);
            }
        })
    });
}

fn wind_turbine_step(c: &mut Criterion) {
    let wt = WindTurbine::new();
    let wind = ShapeSpec::TurbulentWind {
        mean_m_s: 18.0,
        intensity: 0.12,
        length_scale_m: 600.0,
        sample_s: 0.05,
        seed: 1,
    }
    .build(&ShapeContext {
        duration_s: 4400.0,
        base_dir: Path::new("."),
    })
    .unwrap();
    let mut rk = Rk4::new(10, 1, 0);
    let x0 = wt.trim(&[18.0]).unwrap();
    let mut x = x0.clone();
    let u = [x0[0], x0[2], x0[4], x0[9]];
    let mut t = 0.0;
    c.bench_function("wind turbine RK4 step (turbulent wind)", |b| {
        b.iter(|| {
            let mut exo = |t: f64, d: &mut [f64], _f: &mut [f64]| d[0] = wind.value(t);
            rk.step(&wt, t, 0.01, black_box(&mut x), black_box(&u), &mut exo);
            t += 0.01;
            if t > 4000.0 {
                t = 0.0;
                x.copy_from_slice(&x0);
            }
        })
    });
}

fn config(name: &str) -> Scenario {
    Scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/scenarios")
            .join(name),
    )
    .unwrap()
}

fn runs(c: &mut Criterion) {
    // 60 s at 1 kHz: the book's case 3 (both motors faulty), disturbances and noise on.
    let mut s = config("helicopter-case3.toml");
    s.duration = plants::time::SimTime::from_secs_f64(60.0).unwrap();
    s.steps = 60_000;
    let mut ctrl = scenario_controller(&s).unwrap();
    let mut sim = Simulator::new(s);
    let mut g = c.benchmark_group("runs");
    g.sample_size(30);
    g.bench_function(
        "helicopter 60 s at 1 kHz (faults, disturbances, noise; no recording)",
        |b| b.iter(|| black_box(sim.run(ctrl.as_mut(), false).0.steps)),
    );
    g.bench_function("helicopter 60 s at 1 kHz (recorded)", |b| {
        b.iter(|| black_box(sim.run(ctrl.as_mut(), true).1))
    });
    let s = config("wind-turbine-fault7.toml");
    let mut ctrl = scenario_controller(&s).unwrap();
    let mut sim = Simulator::new(s);
    g.sample_size(10);
    g.bench_function(
        "wind turbine 4400 s at 100 Hz, baseline controller (no recording)",
        |b| b.iter(|| black_box(sim.run(ctrl.as_mut(), false).0.steps)),
    );
    g.finish();
}

criterion_group!(benches, helicopter_step, wind_turbine_step, runs);
criterion_main!(benches);
