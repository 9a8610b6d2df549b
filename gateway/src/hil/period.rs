//! The gateway's per-period mode logic, bus-independent and sans-IO: what a measurement
//! and a controller command do in each mode. The MAVLink core ([`super::core`]) and the
//! CAN core (`app::run_can`) decode frames into named SI signals, name the period by a
//! key (MAVLink: the measurement's `time_usec`; CAN: the SYNC's step index k), call
//! `handle_*` here and encode what [`PeriodLoop::applied`] holds; nothing here knows a bus.
//!
//! - **control**: y_k → the FE/FTC law → u_k;
//! - **augment**: y_k → the observer's estimate, then the period waits for the external
//!   controller's command u_base,k; u_k = u_base,k + K_f f̂_k (K_f f̂ left out while the
//!   plant's measurements are lost: the estimate is stale);
//! - **monitor**: y_k → the estimate; the controller's command (observed, never sent)
//!   drives the observer; in lockstep a command that overtakes its measurement (two
//!   sockets, or two taps of one bus) waits in one slot for it.
//!
//! The plant's limits clamp every command we send, last, whatever the law says; the
//! observer advances with what was applied. Controller liveness (augment): no command for
//! `timeout` ns → the controller failsafe (hold, zero or neutral instead of the baseline)
//! until a command comes again; a period already waiting when the controller is declared
//! lost can be answered with the failsafe command ([`PeriodLoop::answer_pending_with_failsafe`],
//! what lockstep needs: the plant waits for that answer). Any command proves the
//! controller alive, even one for a period already answered. Time is `now_ns` (monotonic,
//! for liveness) and `now` (the period's simulated time, for the law). No allocation per
//! period.

use super::config::{ClockMode, Mode};
use super::failsafe::{Failsafe, FailsafeAction, Transition};
use crate::runtime::AugmentLoop;
use bus::health::LinkHealth;
use plants::plant::Controller;
use plants::spec::PlantSpec;
use plants::time::SimTime;

/// The law the gateway runs.
pub enum Law {
    /// Control mode: the FE/FTC loop.
    Control(Box<dyn Controller>),
    /// Augment/monitor: the observer driven by the applied command.
    Fe(Box<AugmentLoop>),
}

impl Law {
    /// Names of the law's signals (estimates first).
    pub fn signal_names(&self) -> Vec<String> {
        match self {
            Law::Control(c) => c.signal_names(),
            Law::Fe(f) => f.signal_names().to_vec(),
        }
    }
}

/// What a measurement led to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeasurementOutcome {
    /// Send [`PeriodLoop::applied`] to the plant; the period is complete.
    Command {
        /// A failsafe command (plant or controller side), not the law's.
        failsafe: bool,
    },
    /// Augment: forward the measurement to the controller and wait for its command.
    /// Monitor: wait for the controller's command on the bus.
    AwaitController,
    /// Monitor: the command that overtook this measurement completed the period.
    Completed,
}

/// What a controller command led to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandOutcome {
    /// For no waiting period (late, repeated, or during the controller failsafe): dropped.
    Stale,
    /// Monitor in lockstep: ahead of its measurement, kept for it.
    Early,
    /// Augment: send [`PeriodLoop::applied`] (baseline + compensation) with the period's
    /// key; the period is complete.
    Command,
    /// Monitor: the observer took the command; the period is complete.
    Completed,
}

/// A change of the controller's liveness (augment).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ControllerEvent {
    /// No command for `silent_s`: the failsafe replaces the baseline.
    Lost {
        /// Silence, s.
        silent_s: f64,
        /// The failsafe action.
        action: FailsafeAction,
    },
    /// Commands again after `outage_s`.
    Back {
        /// Outage, s.
        outage_s: f64,
    },
}

/// What the period logic counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PeriodCounts {
    /// Controller commands that met their period.
    pub baselines: u64,
    /// Controller commands for no waiting period (dropped).
    pub stale_baselines: u64,
    /// Commands changed by the final clamp.
    pub saturated_commands: u64,
    /// Controller failsafe entries and recoveries.
    pub controller_failsafe: (u64, u64),
}

/// The per-period state machine of one gateway.
pub struct PeriodLoop {
    mode: Mode,
    clock: ClockMode,
    law: Law,
    limits: Vec<(f64, f64)>,
    y: Vec<f64>,
    u: Vec<f64>,
    u_base: Vec<f64>,
    comp: Vec<f64>,
    applied: Vec<f64>,
    measurements: u64,
    last_key: u64,
    pending: Option<u64>,
    early_key: Option<u64>,
    early_u: Vec<f64>,
    controller: LinkHealth,
    controller_failsafe: Failsafe,
    events: Option<ControllerEvent>,
    /// What was counted.
    pub counts: PeriodCounts,
}

impl PeriodLoop {
    /// A loop for `spec`'s inputs and outputs; `controller_timeout_ns` is the augment-mode
    /// silence after which the controller failsafe (`action`, `neutral`) takes over.
    pub fn new(
        mode: Mode,
        clock: ClockMode,
        law: Law,
        spec: &PlantSpec,
        action: FailsafeAction,
        neutral: Vec<f64>,
        controller_timeout_ns: u64,
    ) -> PeriodLoop {
        let (m, p) = (spec.inputs.len(), spec.outputs.len());
        let limits = spec
            .inputs
            .iter()
            .map(|i| {
                (
                    i.min.unwrap_or(f64::NEG_INFINITY),
                    i.max.unwrap_or(f64::INFINITY),
                )
            })
            .collect();
        PeriodLoop {
            mode,
            clock,
            law,
            limits,
            y: vec![f64::NAN; p],
            u: vec![0.0; m],
            u_base: vec![0.0; m],
            comp: vec![0.0; m],
            applied: vec![0.0; m],
            measurements: 0,
            last_key: 0,
            pending: None,
            early_key: None,
            early_u: vec![0.0; m],
            controller: LinkHealth::new(controller_timeout_ns),
            controller_failsafe: Failsafe::new(action, neutral),
            events: None,
            counts: PeriodCounts::default(),
        }
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The law.
    pub fn law(&self) -> &Law {
        &self.law
    }

    /// The measurement of the coming period, to be filled before
    /// [`PeriodLoop::handle_measurement`] (plant output order).
    pub fn y_mut(&mut self) -> &mut [f64] {
        &mut self.y
    }

    /// The last measurement.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// The command applied in the last completed period (clamped; monitor: observed).
    pub fn applied(&self) -> &[f64] {
        &self.applied
    }

    /// The controller's command of the last completed period (0 in control mode).
    pub fn baseline(&self) -> &[f64] {
        &self.u_base
    }

    /// The compensation added to it (augment).
    pub fn compensation(&self) -> &[f64] {
        &self.comp
    }

    /// The key of the period waiting for the controller's command, if any.
    pub fn pending(&self) -> Option<u64> {
        self.pending
    }

    /// Measurements taken.
    pub fn measurements(&self) -> u64 {
        self.measurements
    }

    /// Whether the controller failsafe is active (augment).
    pub fn controller_failsafe_active(&self) -> bool {
        self.controller_failsafe.is_active()
    }

    /// The law's signals (estimates first), into `out`.
    pub fn signals(&self, out: &mut [f64]) {
        match &self.law {
            Law::Control(c) => c.signals(out),
            Law::Fe(f) => f.signals(out),
        }
    }

    /// A controller liveness change, once.
    pub fn poll_event(&mut self) -> Option<ControllerEvent> {
        self.events.take()
    }

    /// When the controller times out if nothing comes (augment).
    pub fn poll_timeout(&self) -> Option<u64> {
        (self.mode == Mode::Augment)
            .then(|| self.controller.poll_timeout())
            .flatten()
    }

    /// Check the controller's timeout (augment).
    pub fn handle_timeout(&mut self, now_ns: u64) {
        if self.mode == Mode::Augment {
            self.poll_controller(now_ns);
        }
    }

    fn poll_controller(&mut self, now_ns: u64) {
        let Some(e) = self.controller.poll(now_ns) else {
            return;
        };
        let ev = match self.controller_failsafe.handle_event(e) {
            Some(Transition::Entered { silent_s }) => {
                self.counts.controller_failsafe.0 += 1;
                ControllerEvent::Lost {
                    silent_s,
                    action: self.controller_failsafe.action(),
                }
            }
            Some(Transition::Left { outage_s }) => {
                self.counts.controller_failsafe.1 += 1;
                ControllerEvent::Back { outage_s }
            }
            None => return,
        };
        self.events = Some(ev);
    }

    /// Clamp `self.u` to the plant's limits into `applied` (the last stage).
    fn clamp_into_applied(&mut self) {
        let mut sat = false;
        for ((a, &v), &(lo, hi)) in self.applied.iter_mut().zip(&self.u).zip(&self.limits) {
            let c = if v.is_finite() {
                v.clamp(lo, hi)
            } else {
                0.0_f64.clamp(lo, hi)
            };
            sat |= c != v;
            *a = c;
        }
        self.counts.saturated_commands += sat as u64;
    }

    /// Replace the applied command by `fs`'s (hold: the last applied one), clamped: the
    /// plant-side failsafe sent between measurements.
    pub fn failsafe_command(&mut self, fs: &Failsafe) {
        fs.command(&self.applied, &mut self.u);
        self.u_base.fill(0.0);
        self.comp.fill(0.0);
        self.clamp_into_applied();
    }

    fn complete(&mut self) {
        if let Law::Fe(f) = &mut self.law {
            f.handle_applied(&self.applied);
        }
        self.pending = None;
    }

    /// A new measurement (already in [`PeriodLoop::y_mut`]) for the period `key` at
    /// simulated time `now`. `plant_failsafe`: the plant-side failsafe, when active
    /// (control: its command replaces the law's, which still steps).
    pub fn handle_measurement(
        &mut self,
        now: SimTime,
        key: u64,
        plant_failsafe: Option<&Failsafe>,
    ) -> MeasurementOutcome {
        self.measurements += 1;
        self.last_key = key;
        if self.mode == Mode::Control {
            if let Law::Control(c) = &mut self.law {
                c.step(now, &self.y, &mut self.u);
            }
            self.u_base.fill(0.0);
            self.comp.fill(0.0);
            if let Some(fs) = plant_failsafe {
                fs.command(&self.applied, &mut self.u);
            }
            self.clamp_into_applied();
            return MeasurementOutcome::Command {
                failsafe: plant_failsafe.is_some(),
            };
        }
        // An unanswered period (real time): the plant kept the last command.
        if self.pending.take().is_some() {
            if let Law::Fe(f) = &mut self.law {
                f.handle_applied(&self.applied);
            }
        }
        if let Law::Fe(f) = &mut self.law {
            f.handle_measurement(&self.y);
        }
        if self.mode == Mode::Augment && self.controller_failsafe.is_active() {
            self.controller_failsafe_into_u();
            self.complete();
            return MeasurementOutcome::Command { failsafe: true };
        }
        self.pending = Some(key);
        if self.mode == Mode::Monitor && self.early_key == Some(key) {
            self.early_key = None;
            self.counts.baselines += 1;
            self.applied.copy_from_slice(&self.early_u);
            self.u_base.copy_from_slice(&self.early_u);
            self.complete();
            return MeasurementOutcome::Completed;
        }
        MeasurementOutcome::AwaitController
    }

    fn controller_failsafe_into_u(&mut self) {
        self.controller_failsafe.command(&self.applied, &mut self.u);
        self.comp.fill(0.0);
        self.u_base.copy_from_slice(&self.u);
        self.clamp_into_applied();
    }

    /// Augment, the controller declared lost while a period waits for it: answer that
    /// period with the failsafe command (returns its key; send [`PeriodLoop::applied`]).
    pub fn answer_pending_with_failsafe(&mut self) -> Option<u64> {
        if self.mode != Mode::Augment || !self.controller_failsafe.is_active() {
            return None;
        }
        let key = self.pending?;
        self.controller_failsafe_into_u();
        self.complete();
        Some(key)
    }

    /// The controller's command `ub` (plant input order) for the period `key`, at
    /// `now_ns`. `plant_lost`: the plant's measurements are lost (augment: the baseline
    /// passes through without compensation).
    pub fn handle_command(
        &mut self,
        now_ns: u64,
        key: u64,
        ub: &[f64],
        plant_lost: bool,
    ) -> CommandOutcome {
        // proof of life, whatever period it is for
        self.controller.handle_data(now_ns);
        if self.mode == Mode::Augment {
            self.poll_controller(now_ns);
        }
        let matches = match self.pending {
            Some(t) => self.clock == ClockMode::Realtime || key == t,
            None => false,
        };
        if !matches {
            let ahead = self.measurements == 0 || key > self.last_key;
            if self.mode == Mode::Monitor && self.clock == ClockMode::Lockstep && ahead {
                if self.early_key.is_some() {
                    self.counts.stale_baselines += 1;
                }
                self.early_key = Some(key);
                self.early_u.copy_from_slice(ub);
                return CommandOutcome::Early;
            }
            self.counts.stale_baselines += 1;
            return CommandOutcome::Stale;
        }
        self.counts.baselines += 1;
        self.u_base.copy_from_slice(ub);
        if self.mode == Mode::Monitor {
            self.applied.copy_from_slice(ub);
            self.complete();
            return CommandOutcome::Completed;
        }
        if plant_lost {
            self.comp.fill(0.0);
        } else if let Law::Fe(f) = &self.law {
            f.compensation(&mut self.comp);
        }
        for ((a, b), c) in self.u.iter_mut().zip(ub).zip(&self.comp) {
            *a = b + c;
        }
        self.clamp_into_applied();
        self.complete();
        CommandOutcome::Command
    }
}
