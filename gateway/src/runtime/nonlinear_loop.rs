//! The nonlinear FE/FTC loop of chapter 9 (and any loop with an adaptive sliding-mode
//! term): nonlinear ASUIO `ż = Mz + Gu + Ly + N_g ḡ(x̂̄)`, `x̂̄ = z + Hy`, and the adaptive
//! sliding-mode law `u = K x̂ + K_f f̂ − ϱ s/(‖s‖ + θ₀)`, `s = N₁x̂`, `ϱ = η̂ + ε`,
//! `dη̂/dt = σ‖s‖` (the gains file stores K and K_f in the u = K x̂ + K_f f̂ convention, so
//! the book's u₀ = −K_x x̂ − K_f f̂ is stored as K = −K_x, K_f = −B†F).
//!
//! **Discretisation.** The controller's own state (z, η̂) follows its continuous-time ODE
//! with the measurement held over the period, integrated by RK4 with the command
//! recomputed at every stage (the law is part of the ODE, not a held input: a held u
//! would put a sample of delay into the observer-to-law loop, see [`super::ftc_loop`]).
//! The command sent for the period is the law at its start. The optional output filter is
//! the book's first-order low-pass, discretised exactly.
//!
//! **Input limits.** The law's command is clamped to the plant's input limits inside the
//! ODE, so the observer is driven by the command actually sent and the fault it estimates
//! is the one the recording scores, u_applied − u_sent. This departs from the book's
//! composite fault f₀ = sat(u₀ + f_a) − u₀ (which counts the law's own saturation as a
//! fault, so f̂ and u₀ wind up together while an actuator is stuck or saturated): measured
//! on `helicopter-stuck-loe`, the stuck-window FE RMSE fell from 1.02 V (unclamped law) to
//! 0.81 V, and the separated design's fault-free FE RMSE from 13 V (its chattering law
//! counted as fault) to 0.16 V.
//!
//! Allocation-free per step (buffers from `new`).
#![allow(non_snake_case)]

use crate::gains::{Gains, GainsError};
use nalgebra::{DMatrix, DVector};
use plants::design::{DesignModel, VectorFn};
use plants::plant::Controller;
use plants::spec::PlantSpec;
use plants::time::SimTime;

/// The nonlinear loop.
#[derive(Clone)]
pub struct NonlinearFtcLoop {
    name: String,
    M: DMatrix<f64>,
    G: DMatrix<f64>,
    L: DMatrix<f64>,
    H: DMatrix<f64>,
    Ng: Option<DMatrix<f64>>,
    g: Option<VectorFn>,
    K: DMatrix<f64>,
    Kf: DMatrix<f64>,
    N1: Option<DMatrix<f64>>,
    epsilon: f64,
    sigma: f64,
    theta0: f64,
    state_rows: Vec<usize>,
    fault_rows: Vec<usize>,
    output_map: Vec<usize>,
    input_map: Vec<usize>,
    input_offset: Vec<f64>,
    limits: super::InputLimits,
    u_lo: Vec<f64>,
    u_hi: Vec<f64>,
    dt_s: f64,
    substeps: u32,
    filter_a: Option<f64>,
    started: bool,
    // State.
    z: DVector<f64>,
    eta: f64,
    yf: DVector<f64>,
    // Work.
    k_z: [DVector<f64>; 4],
    k_eta: [f64; 4],
    z_tmp: DVector<f64>,
    xbar: DVector<f64>,
    xhat: DVector<f64>,
    fhat: DVector<f64>,
    xhat0: DVector<f64>,
    fhat0: DVector<f64>,
    gbuf: Vec<f64>,
    gbar: DVector<f64>,
    s: DVector<f64>,
    u: DVector<f64>,
    u_out: DVector<f64>,
    s_norm: f64,
    signal_names: Vec<String>,
}

impl std::fmt::Debug for NonlinearFtcLoop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NonlinearFtcLoop")
            .field("name", &self.name)
            .finish()
    }
}

impl NonlinearFtcLoop {
    /// Build from gains for a plant with design model `dm`, at period `dt_s`.
    pub fn new(
        gains: &Gains,
        dm: &DesignModel,
        spec: &PlantSpec,
        dt_s: f64,
    ) -> Result<Self, GainsError> {
        let here = dm.fingerprint();
        if gains.provenance.plant_fingerprint != here {
            return Err(GainsError::WrongPlant {
                gains_plant: gains.provenance.plant.clone(),
                gains: gains.provenance.plant_fingerprint.clone(),
                plant: spec.name.clone(),
                here,
            });
        }
        let o = &gains.observer;
        let nz = o.N.0.len();
        let (n, m, p, q) = (dm.n(), dm.m(), dm.p(), dm.q());
        let M = o.N.to_matrix("observer.N", nz, nz)?;
        let G = o.G.to_matrix("observer.G", nz, m)?;
        let L = o.L.to_matrix("observer.L", nz, p)?;
        let H = o.H.to_matrix("observer.H", nz, p)?;
        let Ng = match &o.Ng {
            Some(r) => Some(r.to_matrix("observer.Ng", nz, nz)?),
            None => None,
        };
        let K = gains.controller.K.to_matrix("controller.K", m, n)?;
        let Kf = gains.controller.Kf.to_matrix("controller.Kf", m, q)?;
        let (N1, epsilon, sigma, theta0) = match &gains.controller.sliding {
            Some(sg) => (
                Some(sg.N1.to_matrix("controller.sliding.N1", m, n)?),
                sg.epsilon,
                sg.sigma,
                sg.theta0,
            ),
            None => (None, 0.0, 0.0, 0.0),
        };
        for (k, v) in [
            ("controller.sliding.epsilon", epsilon),
            ("controller.sliding.sigma", sigma),
            ("controller.sliding.theta0", theta0),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(GainsError::NonFinite { key: k.into() });
            }
        }
        if o.state_rows.len() != n || o.state_rows.iter().chain(&o.fault_rows).any(|&r| r >= nz) {
            return Err(GainsError::Shape {
                key: "observer.state_rows".into(),
                found: format!("{:?}", o.state_rows),
                want: format!("{n} rows below {nz}"),
            });
        }
        let ls = &gains.loop_settings;
        let filter_a = match ls.output_filter_hz {
            Some(hz) if hz.is_finite() && hz > 0.0 => {
                Some((-std::f64::consts::TAU * hz * dt_s).exp())
            }
            Some(hz) => {
                return Err(GainsError::Parse {
                    path: "loop.output_filter_hz".into(),
                    message: format!("must be positive, got {hz}"),
                })
            }
            None => None,
        };
        let g = if Ng.is_some() {
            dm.nonlinearity.as_ref().map(|l| l.function.clone())
        } else {
            None
        };
        let mut signal_names: Vec<String> = dm
            .state_map
            .iter()
            .map(|&i| format!("estimate:x:{}", spec.states[i].name))
            .collect();
        if !o.fault_rows.is_empty() {
            signal_names.extend(
                dm.fault_names
                    .iter()
                    .map(|f| format!("estimate:fault:{}", super::ftc_loop::fault_column(spec, f))),
            );
        }
        signal_names.extend(["switching_gain".to_string(), "sliding_norm".to_string()]);
        let z0 = DVector::zeros(nz);
        Ok(NonlinearFtcLoop {
            name: gains.provenance.strategy.clone(),
            M,
            G,
            L,
            H,
            Ng,
            g,
            K,
            Kf,
            N1,
            epsilon,
            sigma,
            theta0,
            state_rows: o.state_rows.clone(),
            fault_rows: o.fault_rows.clone(),
            output_map: dm.output_map.clone(),
            input_map: dm.input_map.clone(),
            input_offset: dm.input_offset.clone(),
            limits: super::InputLimits::new(spec),
            u_lo: dm
                .input_map
                .iter()
                .zip(&dm.input_offset)
                .map(|(&i, o)| spec.inputs[i].min.unwrap_or(f64::NEG_INFINITY) - o)
                .collect(),
            u_hi: dm
                .input_map
                .iter()
                .zip(&dm.input_offset)
                .map(|(&i, o)| spec.inputs[i].max.unwrap_or(f64::INFINITY) - o)
                .collect(),
            dt_s,
            substeps: ls.substeps.unwrap_or(1).max(1),
            filter_a,
            started: false,
            k_z: [z0.clone(), z0.clone(), z0.clone(), z0.clone()],
            k_eta: [0.0; 4],
            z_tmp: z0.clone(),
            xbar: z0.clone(),
            z: z0,
            eta: 0.0,
            yf: DVector::zeros(p),
            xhat: DVector::zeros(n),
            fhat: DVector::zeros(o.fault_rows.len()),
            xhat0: DVector::zeros(n),
            fhat0: DVector::zeros(o.fault_rows.len()),
            gbuf: vec![0.0; n],
            gbar: DVector::zeros(nz),
            s: DVector::zeros(m),
            u: DVector::zeros(m),
            u_out: DVector::zeros(m),
            s_norm: 0.0,
            signal_names,
        })
    }

    /// The law at observer state `z`, gain `eta`, held measurement `self.yf`: writes u, and
    /// the derivatives of z and η̂ into `dz`, returns dη̂/dt.
    fn rhs(&mut self, z_is_tmp: bool, eta: f64, dz_index: usize) -> f64 {
        let z = if z_is_tmp { &self.z_tmp } else { &self.z };
        self.xbar.copy_from(z);
        self.xbar.gemv(1.0, &self.H, &self.yf, 1.0);
        for (x, &r) in self.xhat.iter_mut().zip(&self.state_rows) {
            *x = self.xbar[r];
        }
        for (f, &r) in self.fhat.iter_mut().zip(&self.fault_rows) {
            *f = self.xbar[r];
        }
        self.u.gemv(1.0, &self.K, &self.xhat, 0.0);
        if !self.fault_rows.is_empty() {
            self.u.gemv(1.0, &self.Kf, &self.fhat, 1.0);
        }
        let mut deta = 0.0;
        if let Some(N1) = &self.N1 {
            self.s.gemv(1.0, N1, &self.xhat, 0.0);
            let sn = self.s.norm();
            let rho = eta + self.epsilon;
            let denom = sn + self.theta0;
            if denom > 0.0 {
                self.u.axpy(-rho / denom, &self.s, 1.0);
            }
            deta = self.sigma * sn;
            self.s_norm = sn;
        }
        // The command the plant can receive: the observer is driven by what is sent.
        for ((u, lo), hi) in self.u.iter_mut().zip(&self.u_lo).zip(&self.u_hi) {
            *u = u.clamp(*lo, *hi);
        }
        let dz = &mut self.k_z[dz_index];
        dz.gemv(
            1.0,
            &self.M,
            if z_is_tmp { &self.z_tmp } else { &self.z },
            0.0,
        );
        dz.gemv(1.0, &self.G, &self.u, 1.0);
        dz.gemv(1.0, &self.L, &self.yf, 1.0);
        if let (Some(Ng), Some(g)) = (&self.Ng, &self.g) {
            g(self.xhat.as_slice(), &mut self.gbuf);
            self.gbar.fill(0.0);
            for (i, v) in self.gbuf.iter().enumerate() {
                self.gbar[i] = *v;
            }
            dz.gemv(1.0, Ng, &self.gbar, 1.0);
        }
        deta
    }

    /// Current state estimate.
    pub fn state_estimate(&self) -> &[f64] {
        self.xhat.as_slice()
    }

    /// Current fault estimate.
    pub fn fault_estimate(&self) -> &[f64] {
        self.fhat.as_slice()
    }

    /// Current adaptive switching gain η̂.
    pub fn switching_gain(&self) -> f64 {
        self.eta
    }
}

impl Controller for NonlinearFtcLoop {
    fn name(&self) -> &str {
        &self.name
    }

    fn step(&mut self, _now: SimTime, y_plant: &[f64], u_plant: &mut [f64]) {
        // Measurement (filtered).
        for (k, &i) in self.output_map.iter().enumerate() {
            let y = y_plant[i];
            self.yf[k] = match (self.filter_a, self.started) {
                (Some(a), true) => a * self.yf[k] + (1.0 - a) * y,
                _ => y,
            };
        }
        self.started = true;
        // The command of this period: the law at its start.
        self.rhs(false, self.eta, 0);
        self.u_out.copy_from(&self.u);
        self.xhat0.copy_from(&self.xhat);
        self.fhat0.copy_from(&self.fhat);
        // RK4 on (z, η̂) with y held.
        let h = self.dt_s / self.substeps as f64;
        for sub in 0..self.substeps {
            let e0 = self.eta;
            // Stage 1: at the first sub-step k_z[0] already holds the derivative at the start.
            self.k_eta[0] = if sub == 0 {
                self.sigma * self.s_norm
            } else {
                self.rhs(false, e0, 0)
            };
            for (stage, c) in [(1usize, 0.5), (2, 0.5), (3, 1.0)] {
                self.z_tmp.copy_from(&self.z);
                self.z_tmp.axpy(c * h, &self.k_z[stage - 1], 1.0);
                let eta_s = e0 + c * h * self.k_eta[stage - 1];
                self.k_eta[stage] = self.rhs(true, eta_s, stage);
            }
            let [k1, k2, k3, k4] = &self.k_z;
            let h6 = h / 6.0;
            for i in 0..self.z.len() {
                self.z[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
            }
            self.eta +=
                h6 * (self.k_eta[0] + 2.0 * (self.k_eta[1] + self.k_eta[2]) + self.k_eta[3]);
        }
        // Report the estimates of the period start.
        self.xhat.copy_from(&self.xhat0);
        self.fhat.copy_from(&self.fhat0);
        u_plant.fill(0.0);
        for ((&i, ud), u0) in self
            .input_map
            .iter()
            .zip(self.u_out.iter())
            .zip(&self.input_offset)
        {
            u_plant[i] = u0 + ud;
        }
        self.limits.apply(u_plant);
    }

    fn signal_names(&self) -> Vec<String> {
        self.signal_names.clone()
    }

    fn signals(&self, out: &mut [f64]) {
        let n = self.xhat.len();
        out[..n].copy_from_slice(self.xhat.as_slice());
        let q = self.fhat.len();
        out[n..n + q].copy_from_slice(self.fhat.as_slice());
        out[n + q] = self.eta;
        out[n + q + 1] = self.s_norm;
    }
}
