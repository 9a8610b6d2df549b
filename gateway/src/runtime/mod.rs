//! The run-time side of a design: discrete-time observers and control laws that step
//! with the plant, allocation-free, and the [`FtcLoop`] that wires them to a plant's
//! signals (design-model maps, input offsets).
//!
//! No IO and no clock: the loop is driven through [`plants::plant::Controller::step`]
//! with `now` and the measurement, by the simulator, the emulator link or a test.

pub mod augment;
pub mod ftc_loop;
pub mod nonlinear_loop;
pub mod observer;

pub use augment::AugmentLoop;
pub use ftc_loop::FtcLoop;
pub use nonlinear_loop::NonlinearFtcLoop;
pub use observer::LinearObserver;

/// The loop a gains artifact needs: the nonlinear/sliding-mode loop when the gains carry a
/// nonlinear observer term, a sliding-mode term or an output filter, else the linear one.
pub fn build_loop(
    gains: &crate::gains::Gains,
    dm: &plants::design::DesignModel,
    spec: &plants::spec::PlantSpec,
    dt_s: f64,
) -> Result<Box<dyn plants::plant::Controller>, crate::gains::GainsError> {
    let nonlinear = gains.observer.Ng.is_some()
        || gains.controller.sliding.is_some()
        || gains.loop_settings.output_filter_hz.is_some();
    if nonlinear {
        Ok(Box::new(NonlinearFtcLoop::new(gains, dm, spec, dt_s)?))
    } else {
        Ok(Box::new(FtcLoop::new(gains, dm, spec, dt_s)?))
    }
}
