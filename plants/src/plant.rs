//! The [`Plant`] trait (one source of truth for a model) and the [`Controller`] trait that
//! the simulator and the emulator call once per control period.
//!
//! A plant is continuous-time: `derivative` gives ẋ for the *applied* input (after faults
//! and saturation, which the simulator applies). No IO, no clock: time comes in as `t`.

use crate::design::DesignModel;
use crate::spec::PlantSpec;
use crate::time::SimTime;

/// A continuous-time plant model.
pub trait Plant: Send + Sync {
    /// Names, units and limits of the plant's signals.
    fn spec(&self) -> &PlantSpec;

    /// Current parameter values, in the order of `spec().parameters`.
    fn parameters(&self) -> &[f64];

    /// Set one parameter (by index into `spec().parameters`) and recompute whatever
    /// depends on it. Values are checked by the caller against the parameter's spec.
    fn set_parameter(&mut self, index: usize, value: f64);

    /// Parameters of a component fault at fault weight `alpha` ∈ [0, 1] between the
    /// `nominal` and `faulty` parameter vectors. The default is linear per parameter; a
    /// plant whose physics interpolates otherwise (the benchmark's pitch actuator blends
    /// ω_n² and ζω_n) overrides this.
    fn blend_parameters(&self, nominal: &[f64], faulty: &[f64], alpha: f64, out: &mut [f64]) {
        for ((o, n), f) in out.iter_mut().zip(nominal).zip(faulty) {
            *o = n + alpha * (f - n);
        }
    }

    /// ẋ at time `t` (s) for state `x`, applied input `u`, disturbance channels `d` and
    /// actuator fault-channel values `fa` (the plant's own F f).
    fn derivative(&self, t: f64, x: &[f64], u: &[f64], d: &[f64], fa: &[f64], dx: &mut [f64]);

    /// The noise-free measurement, including the plant's sensor fault channels `fs`.
    fn measure(&self, t: f64, x: &[f64], u: &[f64], d: &[f64], fs: &[f64], y: &mut [f64]);

    /// Enforce state constraints (mechanical stops) after an integration step; returns
    /// whether any state is on a stop. The default has no stops.
    fn constrain(&self, _x: &mut [f64]) -> bool {
        false
    }

    /// The design model derived from the current parameters.
    fn design_model(&self) -> DesignModel;

    /// Default initial state.
    fn initial_state(&self) -> Vec<f64> {
        vec![0.0; self.spec().states.len()]
    }

    /// A steady state for constant disturbance values `d`, if the plant can compute one
    /// (the wind turbine's operating point for a wind speed). Used by
    /// `initial_state = "trim"` in scenarios.
    fn trim(&self, _d: &[f64]) -> Option<Vec<f64>> {
        None
    }

    /// The plant's own baseline controller (the wind-turbine benchmark's pitch/torque
    /// controller), if it has one, for control period `dt_s`.
    fn baseline_controller(&self, _dt_s: f64) -> Option<Box<dyn Controller>> {
        None
    }

    /// A boxed copy (plants are cloned per run so parameter changes stay local).
    fn clone_box(&self) -> Box<dyn Plant>;
}

impl Clone for Box<dyn Plant> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// A discrete-time controller called once per control period.
pub trait Controller: Send {
    /// Short name for reports (`open-loop`, `benchmark-baseline`, `sequential`).
    fn name(&self) -> &str;

    /// Compute the commanded input `u` from the measurement `y` taken at `now`.
    /// Must not allocate (it runs on the control path).
    fn step(&mut self, now: SimTime, y: &[f64], u: &mut [f64]);

    /// Names of extra signals the controller exposes (estimates, adaptive gains) for
    /// recording; `signals` writes their current values in the same order.
    fn signal_names(&self) -> Vec<String> {
        Vec::new()
    }

    /// Current values of the signals named by `signal_names`.
    fn signals(&self, _out: &mut [f64]) {}
}
