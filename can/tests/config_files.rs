//! The shipped CAN signal maps and DBCs in config/can/ load, bind every plant signal
//! of the plant they name, and carry typical operating values through a frame.

use ftc_can::signal_map::CanSignalMap;
use std::path::Path;

fn map(name: &str) -> CanSignalMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/can")
        .join(name);
    CanSignalMap::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn round_trip(m: &CanSignalMap, dir: &ftc_can::signal_map::Direction, v: &[f64]) -> Vec<f64> {
    let mut frames = Vec::new();
    m.encode(dir, v, |f| frames.push(f)).unwrap();
    assert_eq!(frames.len(), dir.messages.len());
    let mut back = vec![f64::NAN; v.len()];
    let mut mask = 0;
    for f in &frames {
        mask |= m.decode(dir, f, &mut back).unwrap().unwrap();
    }
    assert_eq!(mask, dir.full_mask());
    back
}

#[test]
fn wind_turbine_map() {
    let m = map("wind-turbine.toml");
    assert_eq!(m.plant, "wind-turbine");
    assert_eq!(
        m.measurement.names(),
        [
            "beta1_rad",
            "beta2_rad",
            "beta3_rad",
            "omega_r_rad_s",
            "omega_g_rad_s",
            "tau_g_nm",
            "power_w",
            "wind_speed_m_s"
        ]
    );
    assert_eq!(m.command.names().len(), 4);
    // rated operation: 1.67 rad/s rotor, 162 rad/s generator, 29.6 kN·m, 4.8 MW
    let y = [0.05, 0.06, 0.3, 1.6755, 162.0, 29_600.0, 4.8e6, 14.2];
    let back = round_trip(&m, &m.measurement, &y);
    for (i, (a, b)) in y.iter().zip(&back).enumerate() {
        let tol = [1.8e-5, 1.8e-5, 1.8e-5, 2.5e-4, 2.5e-3, 5e-4, 0.05, 5e-4][i];
        assert!((a - b).abs() <= tol, "{i}: {a} vs {b}");
    }
    let u = [0.1, 0.2, 1.5, 40_000.0];
    let back = round_trip(&m, &m.command, &u);
    assert!((back[2] - 1.5).abs() < 1.8e-5 && (back[3] - 40_000.0).abs() < 1e-3);
    // a pitch reference beyond 95° is out of the DBC range: reported, not wrapped
    let e = m
        .encode(&m.command, &[0.0, 0.0, 1.7, 0.0], |_| {})
        .unwrap_err();
    assert_eq!(e.signal, "Beta3Ref");
}

#[test]
fn helicopter_map() {
    let m = map("helicopter.toml");
    assert_eq!(m.plant, "helicopter");
    let y = [0.3, -0.2, 0.01, -0.5, 12.5, 0.4];
    let back = round_trip(&m, &m.measurement, &y);
    for (a, b) in y.iter().zip(&back) {
        assert!((a - b).abs() <= 5e-4, "{a} vs {b}");
    }
    let back = round_trip(&m, &m.command, &[11.9, -3.0]);
    assert!((back[0] - 11.9).abs() < 6e-4);
    assert_eq!(m.nodes.gateway, 1);
    assert_eq!(m.nodes.emulator, 2);
}
