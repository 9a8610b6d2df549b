use super::*;
use crate::error::ConfigError;

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios")
}

fn load_str(src: &str) -> Result<Scenario, ConfigError> {
    Scenario::from_str_at(src, Path::new("test.toml"))
}

fn err(src: &str) -> crate::error::Invalid {
    match load_str(src) {
        Ok(_) => panic!("expected an error for:\n{src}"),
        Err(e) => e
            .invalid()
            .cloned()
            .unwrap_or_else(|| panic!("not a content error: {e}")),
    }
}

#[test]
fn every_shipped_scenario_loads() {
    let mut n = 0;
    for entry in std::fs::read_dir(config_dir()).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
            assert!(s.steps > 0);
            n += 1;
        }
    }
    assert!(n >= 20, "only {n} scenarios");
}

#[test]
fn scenario_file_round_trips_through_toml() {
    for name in [
        "helicopter-case3.toml",
        "wind-turbine-benchmark.toml",
        "dc-motor-ch5.toml",
        "aircraft-ch3.toml",
    ] {
        let src = std::fs::read_to_string(config_dir().join(name)).unwrap();
        let raw: ScenarioFile = toml::from_str(&src).unwrap();
        let text = toml::to_string(&raw).unwrap();
        let back: ScenarioFile =
            toml::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
        assert_eq!(raw, back, "{name}");
        // And the re-serialised file validates to the same run.
        let a = Scenario::from_str_at(&src, &config_dir().join(name)).unwrap();
        let b = Scenario::from_str_at(&text, &config_dir().join(name)).unwrap();
        assert_eq!(
            (a.steps, a.x0.clone(), a.faults.clone()),
            (b.steps, b.x0.clone(), b.faults.clone())
        );
    }
}

#[test]
fn degrees_keys_set_radian_states() {
    let s = load_str("plant = 'helicopter'\nduration_s = 1\n[initial_state]\nelevation_deg = 30\npitch_rad = 0.1\n").unwrap();
    assert!((s.x0[0] - 30f64.to_radians()).abs() < 1e-15);
    assert_eq!(s.x0[1], 0.1);
}

#[test]
fn unknown_key_names_line_and_key() {
    let e = err("plant = 'helicopter'\nduration_s = 1\n\n[noise]\nsed = 3\n");
    assert_eq!(e.line, Some(5), "{e:?}");
    assert!(e.message.contains("unknown field `sed`"), "{}", e.message);
    assert!(e.key.starts_with("noise"), "{}", e.key);
}

#[test]
fn wrong_type_is_reported_with_location() {
    let e = err("plant = 'helicopter'\nduration_s = 'long'\n");
    assert_eq!(e.line, Some(2));
    assert_eq!(e.key, "duration_s");
}

#[test]
fn window_ending_before_it_starts() {
    let e = err(
        "plant = 'helicopter'\nduration_s = 10\n\n[[fault]]\nkind = 'actuator-offset'\ntarget = 'front_motor_v'\n\
         start_s = 5\nend_s = 2\nshape = { kind = 'constant', value = 1 }\n",
    );
    assert_eq!(e.key, "fault[0].end_s");
    assert_eq!(e.line, Some(8));
    assert!(e.message.contains("before it starts"));
}

#[test]
fn non_finite_numbers_are_rejected() {
    let e = err("plant = 'helicopter'\nduration_s = 1\n[parameters]\nJ_pitch = nan\n");
    assert_eq!(e.key, "parameters.J_pitch");
    assert_eq!(e.line, Some(4));
    let e = err("plant = 'helicopter'\nduration_s = inf\n");
    assert_eq!(e.key, "duration_s");
    let e = err(
        "plant = 'helicopter'\nduration_s = 1\n[[fault]]\nkind = 'actuator-offset'\ntarget = 'back_motor_v'\n\
         shape = { kind = 'piecewise', pieces = [ { until_s = 0.5, shape = { kind = 'constant', value = -inf } }, { shape = { kind = 'constant', value = 0 } } ] }\n",
    );
    assert_eq!(e.key, "fault[0].shape.pieces[0].shape.value");
    assert_eq!(e.line, Some(6));
}

#[test]
fn unknown_names_list_the_alternatives() {
    let e = err("plant = 'helikopter'\nduration_s = 1\n");
    assert!(
        e.message.contains("helicopter, wind-turbine"),
        "{}",
        e.message
    );
    let e = err("plant = 'helicopter'\nduration_s = 1\n[disturbances]\nwind = { kind = 'constant', value = 3 }\n");
    assert_eq!(e.key, "disturbances.wind");
    assert!(e.message.contains("w_elevation_nm"));
    let e = err("plant = 'helicopter'\nduration_s = 1\n[initial_state]\nyaw = 1\n");
    assert!(e.message.contains("elevation_rad"));
}

#[test]
fn duration_must_be_whole_periods_and_states_inside_stops() {
    let e = err("plant = 'helicopter'\nduration_s = 1.0005\ndt_s = 0.001\n");
    assert_eq!(e.key, "duration_s");
    let e = err("plant = 'helicopter'\nduration_s = 1\n[initial_state]\nelevation_deg = 40\n");
    assert!(e.message.contains("outside"), "{}", e.message);
}

#[test]
fn plant_file_with_inconsistent_matrices() {
    let dir = std::env::temp_dir().join(format!("plants-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plant = dir.join("bad.toml");
    std::fs::write(
        &plant,
        "name = 'mine'\n[matrices]\nA = [[0, 1], [-2, -3]]\nB = [[0], [1]]\nC = [[1, 0]]\nD = [[1], [0], [2]]\n",
    )
    .unwrap();
    let scen = dir.join("s.toml");
    std::fs::write(&scen, "plant_file = 'bad.toml'\nduration_s = 1\n").unwrap();
    let e = Scenario::load(&scen).unwrap_err();
    let inv = e.invalid().unwrap();
    assert!(inv.file.ends_with("bad.toml"), "{e}");
    assert_eq!(inv.key, "matrices.D");
    assert_eq!(inv.line, Some(6));
    // A ragged row.
    std::fs::write(
        &plant,
        "name = 'mine'\n[matrices]\nA = [[0, 1], [-2]]\nB = [[0], [1]]\nC = [[1, 0]]\n",
    )
    .unwrap();
    let e = Scenario::load(&scen).unwrap_err();
    assert_eq!(e.invalid().unwrap().key, "matrices.A[1]");
    // A good one runs and has the named signals.
    std::fs::write(
        &plant,
        "name = 'mine'\n[matrices]\nA = [[0, 1], [-2, -3]]\nB = [[0], [1]]\nC = [[1, 0]]\nF = [[0], [1]]\n\
         [[inputs]]\nname = 'force_n'\nunit = 'N'\nmin = -1\nmax = 1\n",
    )
    .unwrap();
    std::fs::write(
        &scen,
        "plant_file = 'bad.toml'\nduration_s = 1\n[[fault]]\nkind = 'actuator-offset'\ntarget = 'fa'\nshape = { kind = 'constant', value = 1 }\n",
    )
    .unwrap();
    let s = Scenario::load(&scen).unwrap();
    assert_eq!(s.plant.spec().inputs[0].name, "force_n");
    assert_eq!(s.plant.spec().fault_channels[0].name, "fa");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn io_error_names_the_file() {
    let e = Scenario::load(Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/x.toml"));
}
