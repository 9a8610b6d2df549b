//! `ftc-gateway run` on a CAN bus (`--plant-link slcan:…|socketcan:…`): the gateway as the
//! CANopen-style bus master of the loop. [`CanGateway`] is the sans-IO core (frames in
//! through `handle_frame`, SYNC out through `poll_sync`, timers through `handle_timeout`);
//! [`run`] is the IO shell (link, timers, signals, files).
//!
//! Per period: SYNC (0x080, counter + step index k) → the emulator's measurement frames
//! (the DBC messages of `[[measurement]]`) → once all have arrived, y_k goes through the
//! FE/FTC loop (the same `runtime::build_loop` as in-process and on MAVLink), the plant's
//! limits clamp u_k (the final stage no law can skip), and the command frames go out;
//! every `publish_every` periods the fault estimates go out in the `[[estimate]]` frames.
//! Lockstep: the next SYNC follows the command at once, and a SYNC whose measurements do
//! not arrive within `--resend-ms` is sent again (the emulator answers it without
//! stepping). Real time: SYNC on a tokio interval at the control period (missed ticks
//! are skipped, not bunched); late or missing measurements are counted.
//!
//! Liveness: our heartbeat (0x700 + node: boot-up, then operational every
//! `heartbeat_ms`) goes out before the first SYNC, and the first SYNC waits for the
//! emulator's heartbeat. The emulator's heartbeat missing for `heartbeat_timeout_ms`, or
//! no complete measurement for `timeout_periods` periods, enters the failsafe of
//! `hil::failsafe` (hold, zero or neutral, sent every period); both back leaves it. The
//! emulator's `stopped` heartbeat ends the run. Every frame in and out goes to the candump
//! log (`--tlog PATH` names it on CAN). Only `control` mode runs on CAN so far.

use crate::gains::Gains;
use crate::hil::config::{ClockMode, GatewayFile, Mode};
use crate::hil::failsafe::{Failsafe, FailsafeAction};
use anyhow::{bail, Context, Result};
use bus::health::{HealthEvent, LinkHealth, LinkState};
use ftc_can::candump::CandumpWriter;
use ftc_can::canopen::{self, Classified, HeartbeatEvent, HeartbeatMonitor, NmtState};
use ftc_can::signal_map::CanSignalMap;
use ftc_can::transport::{CanEndpoint, CanLink, LinkCounters};
use ftc_can::{CanFrame, FrameKind};
use plants::plant::Controller;
use plants::scenario::Scenario;
use plants::spec::PlantSpec;
use plants::time::SimTime;
use serde::Serialize;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::run_cmd::RunArgs;

/// Whether a link string names a CAN transport.
pub fn is_can_link(s: &str) -> bool {
    s.starts_with("socketcan:") || s.starts_with("socketcanfd:") || s.starts_with("slcan:")
}

/// What the CAN gateway counted.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct CanGatewayStats {
    /// Complete measurements processed (control periods).
    pub measurements: u64,
    /// Command sets sent.
    pub commands_sent: u64,
    /// SYNCs sent.
    pub syncs_sent: u64,
    /// Lockstep: SYNCs sent again because the measurements did not come.
    pub sync_resends: u64,
    /// Real time: periods whose measurements were incomplete at the next SYNC.
    pub periods_missed: u64,
    /// Estimate frames sent.
    pub estimates_sent: u64,
    /// Frames with ids not in the DBC (dropped).
    pub unknown_ids: u64,
    /// DBC frames that did not decode: wrong DLC, RTR, FD on a classic message (dropped).
    pub bad_frames: u64,
    /// Error frames seen.
    pub error_frames: u64,
    /// Measurement frames with non-finite values (dropped).
    pub invalid_values: u64,
    /// Measurement frames outside an awaited period (dropped).
    pub unsolicited: u64,
    /// Commands changed by the plant-limit clamp.
    pub saturated_commands: u64,
    /// Command values outside their DBC signal's range (clamped on the wire).
    pub clamped_on_wire: u64,
    /// Failsafe commands sent.
    pub failsafe_commands: u64,
    /// Emulator heartbeats received.
    pub heartbeats: u64,
}

/// The sans-IO core.
pub struct CanGateway {
    map: CanSignalMap,
    clock: ClockMode,
    dt_ns: u64,
    y_index: Vec<usize>,
    u_index: Vec<usize>,
    est_index: Vec<Option<usize>>,
    law: Box<dyn Controller>,
    limits: Vec<(f64, f64)>,
    y_rx: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
    u_bind: Vec<f64>,
    last_applied: Vec<f64>,
    ctrl: Vec<f64>,
    est_bus: Vec<f64>,
    rx_mask: u64,
    step: u32,
    awaiting: bool,
    sync_counter: u8,
    publish_every: u64,
    failsafe: Failsafe,
    meas_health: LinkHealth,
    meas_lost: bool,
    hb: HeartbeatMonitor,
    hb_lost: bool,
    since_ns: u64,
    started: bool,
    /// The emulator said it stopped (NMT `stopped` heartbeat).
    pub plant_stopped: bool,
    /// Counters.
    pub stats: CanGatewayStats,
    /// Link events as text (the STATUSTEXT of the MAVLink side).
    pub announcements: Vec<String>,
    row: Vec<f64>,
    row_ready: bool,
}

impl CanGateway {
    /// Bind `map` to the plant `spec` and the loop `law`.
    pub fn new(
        map: CanSignalMap,
        spec: &PlantSpec,
        law: Box<dyn Controller>,
        dt_ns: u64,
        clock: ClockMode,
        timeout_periods: u32,
        action: FailsafeAction,
        neutral: Vec<f64>,
        publish_every: u32,
    ) -> Result<CanGateway> {
        let file = map.file.display().to_string();
        let mut y_index = Vec::new();
        for (i, b) in map.measurement.bindings.iter().enumerate() {
            y_index.push(spec.output_index(&b.signal).with_context(|| {
                format!(
                    "{file}: measurement[{i}].signal: `{}` is not an output of {}",
                    b.signal, spec.name
                )
            })?);
        }
        let mut u_index = Vec::new();
        for (i, b) in map.command.bindings.iter().enumerate() {
            u_index.push(spec.input_index(&b.signal).with_context(|| {
                format!(
                    "{file}: command[{i}].signal: `{}` is not an input of {}",
                    b.signal, spec.name
                )
            })?);
        }
        for (j, inp) in spec.inputs.iter().enumerate() {
            if !u_index.contains(&j) {
                bail!("{file}: no [[command]] carries input `{}`", inp.name);
            }
        }
        let names = law.signal_names();
        let est_index: Vec<Option<usize>> = map
            .estimate
            .bindings
            .iter()
            .map(|b| names.iter().position(|n| *n == b.signal))
            .collect();
        let mut announcements = Vec::new();
        for (b, i) in map.estimate.bindings.iter().zip(&est_index) {
            if i.is_none() {
                announcements.push(format!(
                    "CAN: {} ({}) is not an estimate of this loop; not sent",
                    b.signal, b.dbc
                ));
            }
        }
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
        let hb_timeout = map.nodes.heartbeat_timeout_ms * 1_000_000;
        let emu = map.nodes.emulator;
        Ok(CanGateway {
            clock,
            dt_ns,
            y_rx: vec![0.0; y_index.len()],
            y: vec![0.0; spec.outputs.len()],
            u: vec![0.0; spec.inputs.len()],
            u_bind: vec![0.0; u_index.len()],
            last_applied: vec![0.0; spec.inputs.len()],
            ctrl: vec![0.0; names.len()],
            est_bus: vec![0.0; est_index.len()],
            y_index,
            u_index,
            est_index,
            law,
            limits,
            rx_mask: 0,
            step: 0,
            awaiting: false,
            sync_counter: 0,
            publish_every: publish_every.max(1) as u64,
            failsafe: Failsafe::new(action, neutral),
            meas_health: LinkHealth::new(dt_ns.saturating_mul(timeout_periods.max(1) as u64)),
            meas_lost: false,
            hb: HeartbeatMonitor::new(emu, hb_timeout),
            hb_lost: false,
            since_ns: 0,
            started: false,
            plant_stopped: false,
            stats: CanGatewayStats::default(),
            announcements,
            row: Vec::new(),
            row_ready: false,
            map,
        })
    }

    /// CSV columns of the loop rows.
    pub fn columns(&self, spec: &PlantSpec) -> Vec<String> {
        let mut c = vec!["t_s".to_string()];
        c.extend(spec.outputs.iter().map(|o| format!("y:{}", o.name)));
        c.extend(spec.inputs.iter().map(|i| format!("u:{}", i.name)));
        c.extend(self.law.signal_names().iter().map(|s| format!("ctrl:{s}")));
        c.push("failsafe".into());
        c.push("plant_link_up".into());
        c
    }

    /// The row of the last completed period, once.
    pub fn take_row(&mut self) -> Option<&[f64]> {
        if std::mem::take(&mut self.row_ready) {
            Some(&self.row)
        } else {
            None
        }
    }

    /// Whether the emulator's heartbeat arrives.
    pub fn peer_alive(&self) -> bool {
        self.hb.alive()
    }

    /// Whether the failsafe is active.
    pub fn in_failsafe(&self) -> bool {
        self.failsafe.is_active()
    }

    /// Failsafe entries and recoveries.
    pub fn failsafe_counts(&self) -> (u64, u64) {
        (self.failsafe.entries, self.failsafe.recoveries)
    }

    /// Whether the measurements of the last SYNC are still awaited.
    pub fn awaiting(&self) -> bool {
        self.awaiting
    }

    /// The step the next (or current) SYNC carries.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Start watching the links at `now_ns` (timeouts count from here).
    pub fn start(&mut self, now_ns: u64) {
        self.started = true;
        self.since_ns = now_ns;
        self.meas_health.handle_data(now_ns);
    }

    /// SYNC for the next period (lockstep: the next step; real time: `tick`, skipping
    /// periods whose measurements never came).
    pub fn poll_sync(&mut self, tick: Option<u32>, out: &mut Vec<CanFrame>) {
        if let Some(t) = tick {
            if self.awaiting {
                self.stats.periods_missed += 1;
            }
            self.step = self.step.max(t);
        } else if self.awaiting {
            self.stats.sync_resends += 1;
        }
        self.sync_counter = canopen::next_sync_counter(self.sync_counter);
        out.push(canopen::sync(self.sync_counter, self.step));
        self.stats.syncs_sent += 1;
        if !self.awaiting || tick.is_some() {
            self.rx_mask = 0;
        }
        self.awaiting = true;
    }

    fn transition(&mut self, now_ns: u64) {
        let lost = self.meas_lost || self.hb_lost;
        if lost && !self.failsafe.is_active() {
            let silent = now_ns.saturating_sub(self.since_ns);
            self.failsafe
                .handle_event(HealthEvent::Lost { silent_ns: silent });
            self.announcements.push(format!(
                "CAN: failsafe ({:?}) at t={:.2} s: {}",
                self.failsafe.action(),
                self.step as f64 * self.dt_ns as f64 * 1e-9,
                if self.hb_lost {
                    "emulator heartbeat lost"
                } else {
                    "no measurements"
                }
            ));
        } else if !lost && self.failsafe.is_active() {
            self.failsafe
                .handle_event(HealthEvent::Recovered { outage_ns: 0 });
            self.announcements.push(format!(
                "CAN: failsafe left at t={:.2} s",
                self.step as f64 * self.dt_ns as f64 * 1e-9
            ));
        }
    }

    /// Timers: heartbeat and measurement timeouts; in failsafe (real time), the failsafe
    /// command for this period.
    pub fn handle_timeout(&mut self, now_ns: u64, out: &mut Vec<CanFrame>) {
        if !self.started {
            return;
        }
        if let Some(HeartbeatEvent::Lost { silent_ns }) = self.hb.poll(now_ns, self.since_ns) {
            self.hb_lost = true;
            self.announcements.push(format!(
                "CAN: emulator heartbeat lost ({:.2} s silent)",
                silent_ns as f64 * 1e-9
            ));
        }
        if let Some(HealthEvent::Lost { .. }) = self.meas_health.poll(now_ns) {
            self.meas_lost = true;
        }
        self.transition(now_ns);
        if self.failsafe.is_active() && self.clock == ClockMode::Realtime {
            self.send_failsafe(out);
        }
    }

    fn send_failsafe(&mut self, out: &mut Vec<CanFrame>) {
        let mut u = std::mem::take(&mut self.u);
        self.failsafe.command(&self.last_applied, &mut u);
        self.send_command(&u, out);
        self.u = u;
        self.stats.failsafe_commands += 1;
    }

    fn send_command(&mut self, u: &[f64], out: &mut Vec<CanFrame>) {
        for (b, &j) in self.u_index.iter().enumerate() {
            self.u_bind[b] = u[j];
        }
        let mut frames = [CanFrame::data(ftc_can::CanId::Standard(0), &[]).expect("empty"); 8];
        let mut n = 0;
        let strict = self.map.encode(&self.map.command, &self.u_bind, |f| {
            if n < frames.len() {
                frames[n] = f;
                n += 1;
            }
        });
        if strict.is_err() {
            // outside a DBC range: clamp on the wire, count, never wrap
            n = 0;
            for &mi in &self.map.command.messages {
                let m = self.map.message(mi);
                let mut vals = [0.0f64; 64];
                for (k, s) in m.signals.iter().enumerate().take(64) {
                    vals[k] = s.offset;
                }
                for (b, bind) in self.map.command.bindings.iter().enumerate() {
                    if bind.message == mi && bind.dbc_signal < 64 {
                        vals[bind.dbc_signal] = bind.scale * self.u_bind[b] + bind.offset;
                    }
                }
                let (f, c) = m.encode_clamped(&vals[..m.signals.len().min(64)]);
                self.stats.clamped_on_wire += c as u64;
                if n < frames.len() {
                    frames[n] = f;
                    n += 1;
                }
            }
        }
        out.extend_from_slice(&frames[..n]);
        self.last_applied.copy_from_slice(u);
        self.stats.commands_sent += 1;
    }

    /// A frame from the bus; frames to send are appended to `out`.
    pub fn handle_frame(&mut self, now_ns: u64, f: &CanFrame, out: &mut Vec<CanFrame>) {
        if f.kind() == FrameKind::Error {
            self.stats.error_frames += 1;
            return;
        }
        match canopen::classify(f) {
            Classified::Heartbeat { node, state } if node == self.map.nodes.emulator => {
                self.stats.heartbeats += 1;
                if self.hb.handle_beat(now_ns, state).is_some() && self.hb_lost {
                    self.announcements
                        .push("CAN: emulator heartbeat back".into());
                }
                self.hb_lost = false;
                if state == NmtState::Stopped {
                    self.plant_stopped = true;
                }
                self.transition(now_ns);
                return;
            }
            Classified::Heartbeat { .. } | Classified::Sync { .. } => return,
            Classified::Malformed(_) => {
                self.stats.bad_frames += 1;
                return;
            }
            Classified::Other => {}
        }
        let mut vals = [0.0f64; 64];
        let n = self.y_rx.len();
        match self.map.decode(&self.map.measurement, f, &mut vals[..n]) {
            Ok(Some(bit)) => {
                if !self.awaiting {
                    self.stats.unsolicited += 1;
                    return;
                }
                let mi = self.map.db.index_of(f.id()).expect("decoded");
                let mut finite = true;
                for (b, bind) in self.map.measurement.bindings.iter().enumerate() {
                    if bind.message == mi && !vals[b].is_finite() {
                        finite = false;
                    }
                }
                if !finite {
                    self.stats.invalid_values += 1;
                    return;
                }
                for (b, bind) in self.map.measurement.bindings.iter().enumerate() {
                    if bind.message == mi {
                        self.y_rx[b] = vals[b];
                    }
                }
                self.rx_mask |= bit;
                if self.rx_mask == self.map.measurement.full_mask() {
                    self.complete(now_ns, out);
                }
            }
            Ok(None) => {
                if !self.map.knows(f.id()) {
                    self.stats.unknown_ids += 1;
                }
            }
            Err(_) => self.stats.bad_frames += 1,
        }
    }

    fn complete(&mut self, now_ns: u64, out: &mut Vec<CanFrame>) {
        self.awaiting = false;
        self.rx_mask = 0;
        self.meas_health.handle_data(now_ns);
        if self.meas_lost {
            self.meas_lost = false;
            self.transition(now_ns);
        }
        for (b, &i) in self.y_index.iter().enumerate() {
            self.y[i] = self.y_rx[b];
        }
        let now = SimTime(self.step as u64 * self.dt_ns);
        let mut u = std::mem::take(&mut self.u);
        self.law.step(now, &self.y, &mut u);
        // safety last: the plant's limits, whatever the law says
        let mut saturated = false;
        for (v, (lo, hi)) in u.iter_mut().zip(&self.limits) {
            let c = if v.is_finite() {
                v.clamp(*lo, *hi)
            } else {
                0.0f64.clamp(*lo, *hi)
            };
            if c != *v {
                saturated = true;
            }
            *v = c;
        }
        self.stats.saturated_commands += saturated as u64;
        if self.failsafe.is_active() {
            self.failsafe.command(&self.last_applied, &mut u);
            self.stats.failsafe_commands += 1;
        }
        self.send_command(&u, out);
        self.u = u;
        self.stats.measurements += 1;
        self.law.signals(&mut self.ctrl);
        if (self.stats.measurements - 1).is_multiple_of(self.publish_every)
            && !self.est_index.is_empty()
        {
            for (b, idx) in self.est_index.iter().enumerate() {
                self.est_bus[b] = idx.map(|i| self.ctrl[i]).unwrap_or(0.0);
            }
            for &mi in &self.map.estimate.messages {
                // a message none of whose estimates this loop produces is not sent
                let produced = self
                    .map
                    .estimate
                    .bindings
                    .iter()
                    .zip(&self.est_index)
                    .any(|(b, i)| b.message == mi && i.is_some());
                if !produced {
                    continue;
                }
                let m = self.map.message(mi);
                let mut vals = [0.0f64; 64];
                for (k, s) in m.signals.iter().enumerate().take(64) {
                    vals[k] = s.offset;
                }
                for (b, bind) in self.map.estimate.bindings.iter().enumerate() {
                    if bind.message == mi && bind.dbc_signal < 64 {
                        vals[bind.dbc_signal] = bind.scale * self.est_bus[b] + bind.offset;
                    }
                }
                let (f, _) = m.encode_clamped(&vals[..m.signals.len().min(64)]);
                out.push(f);
                self.stats.estimates_sent += 1;
            }
        }
        self.row.clear();
        self.row.push(now.0 as f64 * 1e-9);
        self.row.extend_from_slice(&self.y);
        self.row.extend_from_slice(&self.last_applied);
        self.row.extend_from_slice(&self.ctrl);
        self.row.push(self.failsafe.is_active() as u8 as f64);
        self.row
            .push((self.meas_health.state() == LinkState::Up) as u8 as f64);
        self.row_ready = true;
        self.step += 1;
    }
}

/// What `run` reports on CAN (JSON).
#[derive(Clone, Debug, Serialize)]
pub struct CanRunReport {
    /// Always "can".
    pub bus: &'static str,
    /// Mode.
    pub mode: Mode,
    /// Clock.
    pub clock: ClockMode,
    /// Plant.
    pub plant: String,
    /// Link string.
    pub link: String,
    /// Signal map.
    pub signal_map: PathBuf,
    /// Where the gains came from.
    pub gains: String,
    /// Measurements processed.
    pub steps: u64,
    /// Core counters.
    pub stats: CanGatewayStats,
    /// Link counters (frames, malformed SLCAN lines, …).
    pub link_counters: LinkCounters,
    /// Everything dropped.
    pub frames_dropped: u64,
    /// Failsafe entries.
    pub failsafe_entries: u64,
    /// Failsafe recoveries.
    pub failsafe_recoveries: u64,
    /// Link events.
    pub announcements: Vec<String>,
    /// Frames sent.
    pub frames_sent: u64,
    /// candump log.
    pub candump: Option<PathBuf>,
    /// Loop CSV.
    pub csv: Option<PathBuf>,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Measurements per wall second.
    pub steps_per_second: f64,
    /// Why the loop ended.
    pub exit: String,
}

/// The CAN signal map for `plant`: `--signal-map`, else `<scenario dir>/../can/<plant>.toml`,
/// else `config/can/<plant>.toml`.
fn map_path(given: Option<&Path>, scenario: Option<&Path>, plant: &str) -> PathBuf {
    if let Some(p) = given {
        return p.to_path_buf();
    }
    if let Some(s) = scenario {
        let beside = s
            .parent()
            .unwrap_or(Path::new("."))
            .join("../can")
            .join(format!("{plant}.toml"));
        if beside.exists() {
            return beside;
        }
    }
    PathBuf::from("config/can").join(format!("{plant}.toml"))
}

/// Dispatch for `run`: `Some` when the plant link is a CAN link (the report is printed or
/// written to `--summary` here, as the MAVLink report would be).
pub fn dispatch(args: &RunArgs) -> Option<Result<CanRunReport>> {
    let link = args.overrides.plant_link.clone().or_else(|| {
        // the scenario's or config file's [gateway] table
        let from_scenario = args
            .scenario
            .as_ref()
            .and_then(|p| Scenario::load(p).ok())
            .and_then(|s| s.gateway.clone())
            .and_then(|t| {
                t.get("plant_link")
                    .and_then(|v| v.as_str())
                    .map(String::from)
            });
        let from_config = args
            .config
            .as_ref()
            .and_then(|p| std::fs::read_to_string(p).ok())
            .and_then(|t| t.parse::<toml::Table>().ok())
            .and_then(|t| {
                t.get("plant_link")
                    .and_then(|v| v.as_str())
                    .map(String::from)
            });
        from_config.or(from_scenario)
    })?;
    if !is_can_link(&link) {
        return None;
    }
    Some(run_blocking(args))
}

/// `run` on CAN, on a fresh current-thread runtime.
pub fn run_blocking(args: &RunArgs) -> Result<CanRunReport> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    rt.block_on(run(args))
}

async fn shutdown_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = match signal(SignalKind::terminate()) {
        Ok(s) => s,
        Err(_) => return std::future::pending().await,
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}

fn unix_us_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

fn write_row(w: &mut impl Write, row: &[f64]) -> std::io::Result<()> {
    for (i, v) in row.iter().enumerate() {
        if i > 0 {
            w.write_all(b",")?;
        }
        write!(w, "{v}")?;
    }
    w.write_all(b"\n")
}

/// The CAN loop: settings as for MAVLink (command line over `--config` over the
/// scenario's `[gateway]` table), the CAN signal map, the same designed or loaded gains.
pub async fn run(args: &RunArgs) -> Result<CanRunReport> {
    let scenario = match &args.scenario {
        Some(p) => Some(Scenario::load(p)?),
        None => None,
    };
    // the plant, and the model of it the loop is built from (as `simulate` does)
    let (plant, model, dm, plant_ref, dt_s, file_cfg, base) = match &scenario {
        Some(s) => {
            let base = s.file.parent().map(Path::to_path_buf).unwrap_or_default();
            let f = match &s.gateway {
                Some(t) => GatewayFile::from_table(t, &s.file)?,
                None => GatewayFile::default(),
            };
            (
                s.plant.clone(),
                s.model_plant.clone(),
                s.design_model(),
                s.plant_ref.clone(),
                s.dt.as_secs_f64(),
                f,
                base,
            )
        }
        None => {
            let name = args.plant.clone().unwrap_or_else(|| "helicopter".into());
            let p = plants::scenario::resolve_plant(&name)?;
            let dt = args.dt_s.unwrap_or(p.spec().sample_time_s);
            let dm = p.design_model();
            (
                p.clone(),
                p,
                dm,
                name,
                dt,
                GatewayFile::default(),
                PathBuf::new(),
            )
        }
    };
    let (file_cfg, file, base) = match &args.config {
        Some(p) => (
            file_cfg.overlay(GatewayFile::load(p)?),
            p.clone(),
            p.parent().map(Path::to_path_buf).unwrap_or_default(),
        ),
        None => (
            file_cfg,
            args.scenario.clone().unwrap_or_else(|| "<defaults>".into()),
            base,
        ),
    };
    let mut cli = args.overrides.clone();
    let abs = |p: &Option<String>| {
        p.as_ref().map(|p| {
            std::env::current_dir()
                .map(|d| d.join(p))
                .unwrap_or_else(|_| PathBuf::from(p))
                .display()
                .to_string()
        })
    };
    cli.gains = abs(&cli.gains);
    cli.signal_map = abs(&cli.signal_map);
    cli.design_options = abs(&cli.design_options);
    // a MAVLink signal map from a scenario's [gateway] table is not ours
    let given_map = cli.signal_map.clone().map(PathBuf::from);
    let cfg = file_cfg.overlay(cli).validate(&file, &base)?;
    if cfg.mode != Mode::Control {
        bail!(crate::hil::config::GatewayConfigError {
            file: file.clone(),
            key: "mode".into(),
            message: format!(
                "{:?} mode is not available on CAN yet (only control); use a MAVLink link",
                cfg.mode
            )
            .to_lowercase(),
        });
    }
    let ep = CanEndpoint::parse(&cfg.plant_link)?;
    let spec = plant.spec().clone();
    let map_file = map_path(given_map.as_deref(), args.scenario.as_deref(), &spec.name);
    let map = CanSignalMap::load(&map_file)?;
    if map.plant != spec.name {
        bail!(
            "CAN signal map {} is for plant `{}`, the gateway runs `{}`",
            map_file.display(),
            map.plant,
            spec.name
        );
    }
    let (gains, gains_source) = match (&cfg.gains, &cfg.strategy) {
        (Some(p), _) => (
            Gains::load(p).with_context(|| format!("loading gains from {}", p.display()))?,
            p.display().to_string(),
        ),
        (None, Some(s)) => {
            super::run_cmd::design_cached(&dm, &plant_ref, s, cfg.design_options.as_deref())?
        }
        (None, None) => bail!(crate::hil::config::GatewayConfigError {
            file: file.clone(),
            key: "strategy".into(),
            message: "give `strategy` (designed at start-up) or `gains` (a file from `design`)"
                .into(),
        }),
    };
    let law = crate::runtime::build_plant_loop(&gains, &dm, model.as_ref(), dt_s)
        .with_context(|| format!("building the loop from {gains_source}"))?;
    let neutral: Vec<f64> = spec
        .inputs
        .iter()
        .map(|i| cfg.neutral.get(&i.name).copied().unwrap_or(0.0))
        .collect();
    let dt_ns = (dt_s * 1e9).round() as u64;
    let bitrate = map.bitrate;
    let node = map.nodes.gateway;
    let emulator_node = map.nodes.emulator;
    let hb_period = Duration::from_millis(map.nodes.heartbeat_ms);
    let mut core = CanGateway::new(
        map,
        &spec,
        law,
        dt_ns,
        cfg.clock,
        cfg.timeout_periods,
        cfg.failsafe,
        neutral,
        10,
    )?;
    let mut link = CanLink::open(&ep, bitrate)
        .await
        .with_context(|| format!("opening the CAN link {}", cfg.plant_link))?;
    if let Some(path) = &args.ready_file {
        let txt = serde_json::json!({ "plant": link.local_addr().map(|a| a.to_string()) });
        std::fs::write(path, txt.to_string())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mut log = match &args.tlog {
        Some(p) => Some(
            CandumpWriter::create(p, link.iface())
                .with_context(|| format!("creating {}", p.display()))?,
        ),
        None => None,
    };
    let mut csv = match &args.csv {
        Some(path) => {
            let mut w = BufWriter::new(
                std::fs::File::create(path)
                    .with_context(|| format!("creating {}", path.display()))?,
            );
            writeln!(w, "{}", core.columns(&spec).join(","))?;
            Some(w)
        }
        None => None,
    };
    let csv_every = args.csv_every.max(1) as u64;
    let resend = Duration::from_millis(100);
    let peer_timeout = Duration::from_secs_f64(args.idle_exit_s.unwrap_or(60.0).max(0.1));
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    let t0 = Instant::now();
    let now_ns = || t0.elapsed().as_nanos() as u64;
    let mut out: Vec<CanFrame> = Vec::with_capacity(32);
    let mut sent = 0u64;
    let mut rows = 0u64;
    out.push(canopen::heartbeat(node, NmtState::BootUp));
    let mut next_hb = Instant::now();
    let mut last_sync = Instant::now();
    let mut last_data = Instant::now();
    let mut started = false;
    let mut ticker = tokio::time::interval(Duration::from_nanos(dt_ns.max(1)));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut tick_index: u32 = 0;
    let t_start = Instant::now();
    let exit: String;
    loop {
        if Instant::now() >= next_hb {
            out.push(canopen::heartbeat(node, NmtState::Operational));
            next_hb += hb_period;
            if next_hb < Instant::now() {
                next_hb = Instant::now() + hb_period;
            }
        }
        if !started && core.peer_alive() {
            started = true;
            core.start(now_ns());
            if cfg.clock == ClockMode::Lockstep {
                core.poll_sync(None, &mut out);
                last_sync = Instant::now();
            }
        }
        if started && cfg.clock == ClockMode::Lockstep && !core.awaiting() && !core.plant_stopped {
            core.poll_sync(None, &mut out);
            last_sync = Instant::now();
        }
        for f in out.drain(..) {
            if link.send(&f).await.context("sending on the CAN link")? {
                sent += 1;
                if let Some(l) = log.as_mut() {
                    l.write(unix_us_now(), &f)
                        .context("writing the candump log")?;
                }
            }
        }
        while let Some(row) = core.take_row() {
            if let Some(w) = csv.as_mut() {
                if rows.is_multiple_of(csv_every) {
                    write_row(w, row).context("writing the loop CSV")?;
                }
            }
            rows += 1;
        }
        if core.plant_stopped {
            exit = "plant stopped".into();
            break;
        }
        if args.max_steps.is_some_and(|m| core.stats.measurements >= m) {
            exit = "max-steps".into();
            break;
        }
        // before the emulator has spoken, wait up to a minute; then `--idle-exit-s`
        if started && last_data.elapsed() > peer_timeout {
            exit = "plant idle".into();
            break;
        }
        if !started && t_start.elapsed() > Duration::from_secs(60) {
            bail!(
                "no heartbeat from the emulator (node {emulator_node}) within 60 s on {}",
                cfg.plant_link
            );
        }
        let resend_at = last_sync + resend;
        let wake = next_hb.min(Instant::now() + Duration::from_millis(50)).min(
            if cfg.clock == ClockMode::Lockstep && core.awaiting() {
                resend_at
            } else {
                next_hb
            },
        );
        let realtime = started && cfg.clock == ClockMode::Realtime;
        tokio::select! {
            biased;
            _ = &mut shutdown => { exit = "signal".into(); break; }
            r = link.recv() => {
                let f = match r {
                    Ok(f) => f,
                    Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                        exit = "plant closed the link".into();
                        break;
                    }
                    Err(e) => return Err(e).context("receiving on the CAN link"),
                };
                last_data = Instant::now();
                if let Some(l) = log.as_mut() {
                    l.write(unix_us_now(), &f).context("writing the candump log")?;
                }
                core.handle_frame(now_ns(), &f, &mut out);
            }
            _ = ticker.tick(), if realtime => {
                core.handle_timeout(now_ns(), &mut out);
                core.poll_sync(Some(tick_index), &mut out);
                tick_index = tick_index.wrapping_add(1);
                last_sync = Instant::now();
            }
            _ = tokio::time::sleep_until(wake.into()) => {
                core.handle_timeout(now_ns(), &mut out);
                if cfg.clock == ClockMode::Lockstep && core.awaiting() && last_sync.elapsed() >= resend {
                    core.poll_sync(None, &mut out);
                    last_sync = Instant::now();
                }
            }
        }
    }
    let wall = t_start.elapsed().as_secs_f64();
    if let Some(l) = log.as_mut() {
        l.flush().context("flushing the candump log")?;
    }
    if let Some(w) = csv.as_mut() {
        w.flush().context("flushing the loop CSV")?;
    }
    let (fe, fr) = core.failsafe_counts();
    let s = core.stats;
    let lc = link.counters;
    Ok(CanRunReport {
        bus: "can",
        mode: cfg.mode,
        clock: cfg.clock,
        plant: spec.name.clone(),
        link: cfg.plant_link.clone(),
        signal_map: map_file,
        gains: gains_source,
        steps: s.measurements,
        stats: s,
        link_counters: lc,
        frames_dropped: s.unknown_ids
            + s.bad_frames
            + s.invalid_values
            + s.unsolicited
            + lc.rx_malformed,
        failsafe_entries: fe,
        failsafe_recoveries: fr,
        announcements: core.announcements.clone(),
        frames_sent: sent,
        candump: args.tlog.clone(),
        csv: args.csv.clone(),
        wall_time_s: wall,
        steps_per_second: s.measurements as f64 / wall.max(1e-9),
        exit,
    })
}

impl CanRunReport {
    /// The same JSON schema as the MAVLink run (so tools read both): the CAN counters
    /// mapped onto the MAVLink ones where they mean the same, the rest as announcements.
    pub fn into_run_report(self) -> super::run_cmd::RunReport {
        let s = self.stats;
        let lc = self.link_counters;
        let stats = crate::hil::GatewayStats {
            measurements: s.measurements,
            commands_sent: s.commands_sent,
            duplicates: s.sync_resends,
            stale: s.unsolicited + s.periods_missed,
            invalid_values: s.invalid_values,
            wrong_source: 0,
            published: s.estimates_sent,
            saturated_commands: s.saturated_commands,
            failsafe_commands: s.failsafe_commands,
            ..Default::default()
        };
        let rx = bus::codec::RxCounters {
            frames: lc.rx_frames,
            junk_bytes: lc.rx_malformed,
            unknown_id: s.unknown_ids,
            bad_payload: s.bad_frames,
            invalid_values: s.invalid_values,
            ..Default::default()
        };
        let mut announcements = self.announcements;
        announcements.push(format!(
            "CAN {}: map {}, {} SYNC sent ({} resent), {} emulator heartbeats, {} error frames, {} malformed SLCAN lines, {} commands clamped on the wire, candump {}",
            self.link,
            self.signal_map.display(),
            s.syncs_sent,
            s.sync_resends,
            s.heartbeats,
            s.error_frames,
            lc.rx_malformed,
            s.clamped_on_wire,
            self.candump
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "-".into())
        ));
        let empty = bus::clock::Histogram::default().summary();
        super::run_cmd::RunReport {
            mode: self.mode,
            clock: self.clock,
            plant: self.plant,
            gains: self.gains,
            steps: self.steps,
            stats,
            rx_plant: rx,
            rx_controller: None,
            frames_dropped: self.frames_dropped,
            failsafe_entries: self.failsafe_entries,
            failsafe_recoveries: self.failsafe_recoveries,
            controller_failsafe_entries: 0,
            controller_failsafe_recoveries: 0,
            latency: empty,
            work: empty,
            deadline: None,
            work_overruns: 0,
            announcements,
            published: Vec::new(),
            frames_sent: self.frames_sent,
            tlog: self.candump,
            csv: self.csv,
            wall_time_s: self.wall_time_s,
            steps_per_second: self.steps_per_second,
            exit: self.exit,
        }
    }
}
