//! Chapter 7, adaptive decoupling (strategy `adaptive-decoupling`): the adaptive
//! sliding-mode augmented-state UIO on the descriptor form and the adaptive backstepping
//! FTC. The observer's error dynamics ė = N e + W(Q f − v) do not contain u, d or ḋ, so
//! the observer is designed without the controller and the controller without the
//! observer (the chapter's "new separation principle").
//!
//! **Letters.** The book writes l for the number of faults and q for the number of
//! perturbations; the design model calls them `q()` and `l()`. This module writes `nf` and
//! `nd` and keeps the book's symbols in formulas.
//!
//! **Model (7.6)/(7.47).** With `rank D₂ = q` (special case, Assumption 7.3) the descriptor
//! state is x̄ = [x; d], E = [I 0], Ā = [A D₁], C̄ = [C D₂], F̄ = F and ȳ = y. Otherwise
//! (general case, Sect. 7.5) D₂ = U_d Σ_d V_dᵀ, [d₁; d₂] = V_dᵀ d, ȳ = U_dᵀ y, x̄ = [x; d₁],
//! Ā = [A D₁₁], C̄ = [U_dᵀC, [Σ_r; 0]], F̄ = [F D₁₂] with [D₁₁ D₁₂] = D₁V_d: d₂ becomes a
//! virtual fault estimated by the sliding term and d̂ = V_d[d̂₁; d̂₂]. The extracted text
//! lost the transposes; this is the reading that matches the recovery formula
//! d̂ = V_d[d̂₁; d̂₂] (digest §5.1). The special case is the general one with U_d = I,
//! V_d = I, and is kept in the plant's own coordinates so the book's printed DC-motor gains
//! can be compared entry by entry.
//!
//! **Parametrisation (7.26)–(7.28), Lemma 7.2.** T, H, N, L are affine in a free
//! Y = [Y₁ Y₂]; every Y satisfies (7.10)–(7.12). The design LMI (Theorem 7.2) is written in
//! M = P Y: He(P𝒯₁ − M𝒯₂ₙ) ≺ −ξI (7.43) and the matching condition P T F̄ = C̄ᵀQ (7.15).
//!
//! **Decisions (where the book is silent or does not reproduce):**
//! 1. *Exact matching by default.* The book relaxes (7.15) to ‖PTF̄ − C̄ᵀQ‖ < β (7.44)
//!    because its strip (7.67) with b = −3 is infeasible with exact matching. Any mismatch
//!    leaks the fault into the error dynamics (ė = Ne + (TF̄ − WQ)f + W(Qf − v)), which
//!    is the coupling the chapter sets out to remove, so the default is the equality;
//!    `adaptive.beta` selects the book's relaxation. The certificate reports the leak
//!    ‖(sI − N)⁻¹(TF̄ − WQ)‖∞ either way.
//! 2. *Why b = −3 fails: a measured fact, checked before solving.* With P T F̄ = C̄ᵀQ the
//!    triple (N, TF̄, QᵀC̄) satisfies V̇ ≤ 2bV + 2yᵀw along ė = Ne + TF̄w, so its zero
//!    dynamics decay faster than b; its zeros contain the invariant zeros of
//!    (A, [F D₁], C, [0 D₂]) (output injection N = TĀ − L̄C̄ does not move them). A strip
//!    with b at or left of the slowest invariant zero is therefore infeasible: for the DC
//!    motor (zero −2.3189) b = −2.30 solves and b = −2.33 does not (cvxpy + Clarabel
//!    agree). Likewise the zeros are modes of the certified motion, so the strip must
//!    contain them: on the lateral aircraft (zero −101.05) (−200, −2) solves and (−30, −2)
//!    does not. The design refuses such a strip with exact matching and names the zero.
//! 3. *Scale and objective.* (7.43) and (7.15) are homogeneous in (P, M, Q), so ξ alone
//!    fixes nothing; the design adds P ⪰ I and minimises ‖M‖₂ (‖Y‖ ≤ ‖M‖/λ_min(P) ≤ ‖M‖),
//!    the smallest free matrix that meets the decay and the strip.
//! 4. *σ₀.* The book's σ₀ = 5 for Example 1 does not reach the sliding mode within 15 s
//!    (digest §10.3: ρ̂ needs ≈ ‖Q‖·|f|); the adaptation rate is an option, and its
//!    default is scaled to the design: σ₀ = 20·‖Q‖ per unit of ‖e_y‖ (see
//!    [`AdaptiveOptions`]).
//! 5. *Backstepping.* The FTC of Sect. 7.6 needs the strict-feedback form (7.55) with
//!    square invertible B_i, i.e. n = r·m; the plant must already be in that form in its own
//!    state coordinates (the chapter does not say how estimates map through a coordinate
//!    change, Remark 7.5). Otherwise (the lateral aircraft, Example 2, which the book uses
//!    for the observer only) the controller is state feedback u = K x̂ − B†F f̂ − B†D₁ d̂
//!    with K from the H∞ state-feedback LMI (2.27), the matched case of Sect. 7.9.
#![allow(non_snake_case)]

use super::augment::pinv;
use super::checks::{self, fmt_complex, hstack, rank, vstack, Zeros};
use super::strategies::{eigs, generator, CertificateReport, Ctx, Design, DesignError};
use crate::certificate::{HinfNorm, HinfOptions, StateSpace};
use crate::gains::{CertificateRecord, ControllerGains, Gains, ObserverGains, Provenance, Rows};
use crate::lmi::{he, BlockMatrix, Expr, LmiError, MatVar, Problem, ScalarVar, Solution};
use crate::runtime::adaptive_loop::{AdaptiveLoopGains, Backstepping, LoopController};
use nalgebra::DMatrix;
use plants::design::DesignModel;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Constraint family labels.
pub mod family {
    /// (7.43).
    pub const DECAY: &str = "observer decay LMI (7.43)";
    /// (7.15) / (7.44).
    pub const MATCHING: &str = "matching condition (7.15)/(7.44)";
    /// (7.67).
    pub const STRIP: &str = "observer pole strip (7.67)";
    /// P ⪰ I, ‖M‖ ≤ t.
    pub const NORMALISATION: &str = "normalisation";
}

/// `[adaptive]` options. Defaults: the book's Example 1 values where they work, documented
/// choices where they do not.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveOptions {
    /// ξ of (7.43) (the book's "γ = 10").
    pub xi: f64,
    /// Relax the matching equality to ‖PTF̄ − C̄ᵀQ‖ < β (7.44); `None`: exact.
    pub beta: Option<f64>,
    /// Observer adaptation rate σ₀ of dρ̂/dt = σ₀‖e_y‖; `None`: 20·‖Q‖.
    pub sigma0: Option<f64>,
    /// Observer switching offset ε (ρ_v = ρ̂ + ε).
    pub epsilon: f64,
    /// Time constant τ of the equivalent-injection filter τ v̇_eq = v − v_eq (s).
    pub tau: f64,
    /// Width θ of the smooth unit vector e_y/(‖e_y‖ + θ) (0: discontinuous, the book's).
    pub smoothing_width: f64,
    /// Backstepping gains c_i (one per block, or one value for all).
    pub c: Vec<f64>,
    /// Backstepping adaptation rates σ_i.
    pub sigma: Vec<f64>,
    /// Backstepping switching offsets ε_i.
    pub epsilon_c: Vec<f64>,
    /// Width of the smooth sign z_i/(‖z_i‖ + θ_c) in the backstepping law (0: discontinuous).
    pub controller_smoothing_width: f64,
    /// Tracking reference x_d of the first block (default: the setpoints of the plant
    /// outputs that measure x₁, else 0).
    pub reference: Option<Vec<f64>>,
    /// Controller: `auto` (backstepping when the plant is in strict-feedback form, else
    /// state feedback), `backstepping` or `state-feedback`.
    pub controller: String,
    /// State feedback gain (m × n) for `state-feedback`; default: designed by (2.27).
    pub K: Option<Vec<Vec<f64>>>,
    /// Pole strip of the designed state feedback.
    pub controller_region: super::options::Region,
}

impl Default for AdaptiveOptions {
    fn default() -> Self {
        AdaptiveOptions {
            xi: 10.0,
            beta: None,
            sigma0: None,
            epsilon: 1.0,
            tau: 1e-3,
            smoothing_width: 0.0,
            c: vec![35.0, 60.0],
            sigma: vec![0.1],
            epsilon_c: vec![0.1],
            controller_smoothing_width: 0.0,
            reference: None,
            controller: "auto".into(),
            K: None,
            controller_region: super::options::Region {
                min_real: -100.0,
                max_real: -0.5,
            },
        }
    }
}

impl AdaptiveOptions {
    /// Check ranges; `Err((key, message))`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((
                    format!("adaptive.{k}"),
                    format!("must be finite and > 0, got {v}"),
                ))
            }
        };
        let nonneg = |k: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((
                    format!("adaptive.{k}"),
                    format!("must be finite and ≥ 0, got {v}"),
                ))
            }
        };
        pos("xi", self.xi)?;
        if let Some(b) = self.beta {
            pos("beta", b)?;
        }
        if let Some(s) = self.sigma0 {
            pos("sigma0", s)?;
        }
        nonneg("epsilon", self.epsilon)?;
        pos("tau", self.tau)?;
        nonneg("smoothing_width", self.smoothing_width)?;
        nonneg(
            "controller_smoothing_width",
            self.controller_smoothing_width,
        )?;
        for (k, v) in [("c", &self.c), ("sigma", &self.sigma)] {
            if v.is_empty() {
                return Err((format!("adaptive.{k}"), "needs at least one value".into()));
            }
            for x in v {
                pos(k, *x)?;
            }
        }
        if self.epsilon_c.is_empty() {
            return Err((
                "adaptive.epsilon_c".into(),
                "needs at least one value".into(),
            ));
        }
        for x in &self.epsilon_c {
            nonneg("epsilon_c", *x)?;
        }
        let r = self.controller_region;
        if !(r.min_real.is_finite() && r.max_real < 0.0 && r.min_real < r.max_real) {
            return Err((
                "adaptive.controller_region".into(),
                format!(
                    "needs min_real < max_real < 0, got ({}, {})",
                    r.min_real, r.max_real
                ),
            ));
        }
        if !["auto", "backstepping", "state-feedback"].contains(&self.controller.as_str()) {
            return Err((
                "adaptive.controller".into(),
                format!(
                    "must be auto, backstepping or state-feedback, got `{}`",
                    self.controller
                ),
            ));
        }
        Ok(())
    }

    fn per_block(v: &[f64], i: usize) -> f64 {
        v.get(i).copied().unwrap_or(*v.last().unwrap_or(&0.0))
    }
}

/// The descriptor model (7.6) (special case) or (7.47) (general case), with the maps back
/// to the plant's signals.
#[derive(Clone, Debug)]
pub struct Descriptor {
    /// n.
    pub n: usize,
    /// m.
    pub m: usize,
    /// p.
    pub p: usize,
    /// Number of faults (the book's l).
    pub nf: usize,
    /// Number of perturbations (the book's q).
    pub nd: usize,
    /// r = rank D₂: perturbations carried as descriptor states (= nd in the special case).
    pub r: usize,
    /// n × (n + r).
    pub E: DMatrix<f64>,
    /// n × (n + r).
    pub Abar: DMatrix<f64>,
    /// n × m.
    pub B: DMatrix<f64>,
    /// n × (nf + nd − r): [F D₁₂].
    pub Fbar: DMatrix<f64>,
    /// p × (n + r).
    pub Cbar: DMatrix<f64>,
    /// ȳ = U_y y (U_dᵀ; I in the special case).
    pub Uy: DMatrix<f64>,
    /// d = V_d [d₁; d₂] (I in the special case).
    pub Vd: DMatrix<f64>,
    /// `true` for the SVD reformulation of Sect. 7.5.
    pub general: bool,
}

impl Descriptor {
    /// n + r.
    pub fn nz(&self) -> usize {
        self.n + self.r
    }

    /// nf + nd − r: faults plus virtual faults.
    pub fn nfbar(&self) -> usize {
        self.Fbar.ncols()
    }
}

/// The chapter's assumptions for `dm`, each failing with the condition it names; on
/// success the descriptor model and what was checked.
pub fn descriptor(dm: &DesignModel) -> Result<(Descriptor, Vec<String>), String> {
    let (n, m, p) = (dm.n(), dm.m(), dm.p());
    let (nf, nd) = (dm.q(), dm.l());
    let (A, B, C, F, D1, D2) = (&dm.A, &dm.B, &dm.C, &dm.F, &dm.D, &dm.D2);
    let mut notes = Vec::new();
    if nf == 0 {
        return Err("it estimates actuator faults, but the design model has none".into());
    }
    if let Err(u) = checks::controllable(A, B) {
        return Err(format!(
            "Assumption 7.1 fails: (A, B) is not controllable (uncontrollable modes {})",
            fmt_complex(&u)
        ));
    }
    if nf + nd > p {
        return Err(format!(
            "l + q ≤ p fails: {nf} fault(s) and {nd} perturbation(s) need at least {} outputs, the plant has {p}",
            nf + nd
        ));
    }
    let r = rank(D2);
    let d = if r == nd {
        // Special case, Assumption 7.3.
        let CF = C * F;
        let rk = rank(&hstack(&[D2, &CF]));
        if rk != nd + nf {
            return Err(format!(
                "rank [D₂ CF] = {rk} ≠ q + l = {} (needed by (7.38) for the matching condition; e.g. a fault of relative degree > 1)",
                nd + nf
            ));
        }
        notes.push(format!(
            "special case (Assumption 7.3): rank D₂ = q = {nd}; rank [D₂ CF] = {rk}"
        ));
        Descriptor {
            n,
            m,
            p,
            nf,
            nd,
            r,
            E: hstack(&[&DMatrix::identity(n, n), &DMatrix::zeros(n, nd)]),
            Abar: hstack(&[A, D1]),
            B: B.clone(),
            Fbar: F.clone(),
            Cbar: hstack(&[C, D2]),
            Uy: DMatrix::identity(p, p),
            Vd: DMatrix::identity(nd, nd),
            general: false,
        }
    } else {
        let r4 = rank(&vstack(&[D1, D2]));
        if r4 != nd {
            return Err(format!(
                "Assumption 7.4 fails: rank [D₁; D₂] = {r4} ≠ q = {nd} (two perturbations act identically)"
            ));
        }
        let r5 = rank(&hstack(&[D2, &(C * F), &(C * D1)]));
        if r5 != nf + nd {
            return Err(format!(
                "Assumption 7.5 fails: rank [D₂ CF CD₁] = {r5} ≠ l + q = {}",
                nf + nd
            ));
        }
        let svd = D2.clone().svd(true, true);
        let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
        // nalgebra returns the thin SVD; complete the bases.
        let Ud = complete_basis(&u, p);
        let Vd = complete_basis(&vt.transpose(), nd);
        let mut sv: Vec<(usize, f64)> = svd.singular_values.iter().copied().enumerate().collect();
        sv.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap());
        // Reorder so that the r nonzero singular values come first (nalgebra sorts them,
        // but be explicit: the formulas need Σ_d = diag(Σ_r, 0)).
        let perm: Vec<usize> = sv.iter().map(|x| x.0).collect();
        let Ud = reorder_first(&Ud, &perm);
        let Vd = reorder_first(&Vd, &perm);
        let Ut = Ud.transpose();
        let Sig = &Ut * D2 * &Vd; // p × nd, diag(Σ_r, 0)
        let D1V = D1 * &Vd;
        let D11 = D1V.columns(0, r).into_owned();
        let D12 = D1V.columns(r, nd - r).into_owned();
        let Dbar2 = Sig.columns(0, r).into_owned();
        let Ct = &Ut * C;
        notes.push(format!(
            "general case (Sect. 7.5): rank D₂ = r = {r} < q = {nd}; Assumption 7.4 rank [D₁; D₂] = {r4}, Assumption 7.5 rank [D₂ CF CD₁] = {r5}; Σ_r = {:?}",
            (0..r).map(|i| Sig[(i, i)]).collect::<Vec<_>>()
        ));
        Descriptor {
            n,
            m,
            p,
            nf,
            nd,
            r,
            E: hstack(&[&DMatrix::identity(n, n), &DMatrix::zeros(n, r)]),
            Abar: hstack(&[A, &D11]),
            B: B.clone(),
            Fbar: hstack(&[F, &D12]),
            Cbar: hstack(&[&Ct, &Dbar2]),
            Uy: Ut,
            Vd,
            general: true,
        }
    };
    // Zeros after the rank conditions: where those fail the pencil is degenerate and its
    // perturbed infinite zeros would be reported as huge finite ones.
    let FD = hstack(&[F, D1]);
    let ZD = hstack(&[&DMatrix::zeros(p, nf), D2]);
    let zeros = match checks::invariant_zeros(A, &FD, C, &ZD) {
        Zeros::Degenerate {
            normal_rank,
            needed,
        } => {
            return Err(format!(
                "Assumption 7.1 fails: [sI − A, −F, −D₁; C, 0, D₂] has normal rank {normal_rank} < n + l + q = {needed}"
            ))
        }
        Zeros::Finite(z) => z,
    };
    let unstable: Vec<_> = zeros.iter().copied().filter(|z| z.re >= 0.0).collect();
    if !unstable.is_empty() {
        return Err(format!(
            "Assumption 7.1 fails: invariant zeros of (A, [F D₁], C, [0 D₂]) in the closed right half-plane: {}",
            fmt_complex(&unstable)
        ));
    }
    notes.push(format!(
        "Assumption 7.1: (A, B) controllable; invariant zeros of (A, [F D₁], C, [0 D₂]): {{{}}}",
        fmt_complex(&zeros)
    ));
    // (7.48)–(7.50) on the descriptor model (the special case's rank [E; C̄] = n + q is
    // Assumption 7.3 again).
    let nz = d.nz();
    let r48 = rank(&vstack(&[&d.E, &d.Cbar]));
    if r48 != nz {
        return Err(format!(
            "the descriptor model is not infinitely observable: rank [E; C̄] = {r48} ≠ n + r = {nz} (7.48)"
        ));
    }
    let EF = vstack(&[
        &hstack(&[&d.E, &d.Fbar]),
        &hstack(&[&d.Cbar, &DMatrix::zeros(p, d.nfbar())]),
    ]);
    let r49 = rank(&EF);
    if r49 != nz + d.nfbar() {
        return Err(format!(
            "the faults cannot be reconstructed: rank [E F̄; C̄ 0] = {r49} ≠ n + l + q = {} (7.38)/(7.49)",
            nz + d.nfbar()
        ));
    }
    notes.push(format!(
        "descriptor model: rank [E; C̄] = {r48} (7.48), rank [E F̄; C̄ 0] = {r49} (7.49); (7.50) on C+ is Assumption 7.1"
    ));
    Ok((d, notes))
}

/// The columns of an orthonormal `k`-column basis whose first columns are those of `U`.
fn complete_basis(U: &DMatrix<f64>, k: usize) -> DMatrix<f64> {
    let c = U.ncols();
    if c >= k {
        return U.columns(0, k).into_owned();
    }
    // Orthogonal complement from the SVD of I − UUᵀ.
    let Pc = DMatrix::identity(k, k) - U * U.transpose();
    let svd = Pc.svd(true, false);
    let mut idx: Vec<usize> = (0..k).collect();
    idx.sort_by(|a, b| {
        svd.singular_values[*b]
            .partial_cmp(&svd.singular_values[*a])
            .unwrap()
    });
    let Uc = svd.u.unwrap();
    let mut out = DMatrix::zeros(k, k);
    out.columns_mut(0, c).copy_from(U);
    for (j, &i) in idx.iter().take(k - c).enumerate() {
        out.set_column(c + j, &Uc.column(i));
    }
    out
}

/// Put the columns listed in `first` (in that order) first.
fn reorder_first(U: &DMatrix<f64>, first: &[usize]) -> DMatrix<f64> {
    let mut out = U.clone();
    let mut j = 0;
    for &i in first {
        out.set_column(j, &U.column(i));
        j += 1;
    }
    let rest: Vec<usize> = (0..U.ncols()).filter(|i| !first.contains(i)).collect();
    for i in rest {
        out.set_column(j, &U.column(i));
        j += 1;
    }
    out
}

/// The constant matrices of (7.26)–(7.28) and Lemma 7.2.
#[derive(Clone, Debug)]
pub struct Parametrisation {
    /// Θ₁^†[I_n; 0].
    pub T1: DMatrix<f64>,
    /// Π₁[I_n; 0].
    pub T2: DMatrix<f64>,
    /// Θ₁^†[0; I_p].
    pub H1: DMatrix<f64>,
    /// Π₁[0; I_p].
    pub H2: DMatrix<f64>,
    /// Λ = ĀΘ₂^†[I; 0].
    pub Lam: DMatrix<f64>,
    /// Λ_L = ĀΘ₂^†[0; I_p].
    pub LamL: DMatrix<f64>,
    /// Π₂[I; 0].
    pub N2: DMatrix<f64>,
    /// Π₂[0; I_p].
    pub L2: DMatrix<f64>,
    /// 𝒯₁ = T₁Λ.
    pub Tc1: DMatrix<f64>,
    /// 𝒯₂ₙ = [T₂Λ; N₂].
    pub Tc2: DMatrix<f64>,
    /// T̂₂ = [T₂; 0].
    pub T2h: DMatrix<f64>,
}

/// The observer matrices of (7.7) for one choice of Y.
#[derive(Clone, Debug)]
pub struct ObserverMatrices {
    /// T.
    pub T: DMatrix<f64>,
    /// H.
    pub H: DMatrix<f64>,
    /// N.
    pub N: DMatrix<f64>,
    /// L = L̄ + NH.
    pub L: DMatrix<f64>,
    /// J = TB.
    pub J: DMatrix<f64>,
}

impl Parametrisation {
    /// Procedure A4–A6.
    pub fn new(d: &Descriptor) -> Parametrisation {
        let (n, p, nz) = (d.n, d.p, d.nz());
        let In0 = vstack(&[&DMatrix::identity(n, n), &DMatrix::zeros(p, n)]);
        let Ip0 = vstack(&[&DMatrix::zeros(n, p), &DMatrix::identity(p, p)]);
        let Th1 = vstack(&[&d.E, &d.Cbar]);
        let Th1p = pinv(&Th1);
        let Pi1 = DMatrix::identity(n + p, n + p) - &Th1 * &Th1p;
        let Th2 = vstack(&[&DMatrix::identity(nz, nz), &d.Cbar]);
        let Th2p = pinv(&Th2);
        let Pi2 = DMatrix::identity(nz + p, nz + p) - &Th2 * &Th2p;
        let Iz0 = vstack(&[&DMatrix::identity(nz, nz), &DMatrix::zeros(p, nz)]);
        let Ipz = vstack(&[&DMatrix::zeros(nz, p), &DMatrix::identity(p, p)]);
        let T1 = &Th1p * &In0;
        let T2 = &Pi1 * &In0;
        let Lam = &d.Abar * &Th2p * &Iz0;
        let N2 = &Pi2 * &Iz0;
        Parametrisation {
            H1: &Th1p * &Ip0,
            H2: &Pi1 * &Ip0,
            LamL: &d.Abar * &Th2p * &Ipz,
            L2: &Pi2 * &Ipz,
            Tc1: &T1 * &Lam,
            Tc2: vstack(&[&(&T2 * &Lam), &N2]),
            T2h: vstack(&[&T2, &DMatrix::zeros(nz + p, n)]),
            T1,
            T2,
            Lam,
            N2,
        }
    }

    /// Columns of Y: Y₁ is nz × (n + p), Y₂ is nz × (nz + p).
    pub fn y_cols(&self) -> (usize, usize) {
        (self.T2.nrows(), self.N2.nrows())
    }

    /// (7.26), (7.28): T, H, N, L, J for Y = [Y₁ Y₂].
    pub fn observer(&self, d: &Descriptor, Y: &DMatrix<f64>) -> ObserverMatrices {
        let (c1, c2) = self.y_cols();
        let Y1 = Y.columns(0, c1).into_owned();
        let Y2 = Y.columns(c1, c2).into_owned();
        let T = &self.T1 - &Y1 * &self.T2;
        let H = &self.H1 - &Y1 * &self.H2;
        let N = &T * &self.Lam - &Y2 * &self.N2;
        let Lb = &T * &self.LamL - &Y2 * &self.L2;
        let L = &Lb + &N * &H;
        let J = &T * &d.B;
        ObserverMatrices { T, H, N, L, J }
    }
}

/// max-abs residuals of (7.10), (7.11), (7.12).
pub fn residuals(d: &Descriptor, o: &ObserverMatrices) -> [f64; 3] {
    let nz = d.nz();
    let r10 = &o.T * &d.Abar - &o.N * &o.T * &d.E - &o.L * &d.Cbar;
    let r11 = &o.T * &d.B - &o.J;
    let r12 = DMatrix::identity(nz, nz) - &o.H * &d.Cbar - &o.T * &d.E;
    [r10.amax(), r11.amax(), r12.amax()]
}

/// The Theorem 7.2 problem.
#[derive(Clone, Debug)]
pub struct Theorem72 {
    /// Problem.
    pub problem: Problem,
    /// P.
    pub P: MatVar,
    /// M = P Y.
    pub M: MatVar,
    /// Q.
    pub Q: MatVar,
    /// ‖M‖ ≤ t.
    pub t: ScalarVar,
}

/// (7.43), (7.15) or (7.44), optionally (7.67), P ⪰ I, min ‖M‖ (see the module doc).
pub fn theorem_7_2(
    d: &Descriptor,
    par: &Parametrisation,
    xi: f64,
    beta: Option<f64>,
    strip: Option<(f64, f64)>,
    margin: f64,
) -> Result<Theorem72, LmiError> {
    let nz = d.nz();
    let k = par.Tc2.nrows();
    let nfb = d.nfbar();
    let mut problem = Problem::new("Theorem 7.2 (7.43)-(7.44)");
    let P = problem.symmetric("P", nz)?;
    let M = problem.full("M", nz, k)?;
    let Q = problem.full("Q", d.p, nfb)?;
    let t = problem.scalar("t")?;
    problem.add_positive_semidefinite(
        "P ⪰ I",
        family::NORMALISATION,
        P.expr() - Expr::identity(nz),
    )?;
    let PN = P * &par.Tc1 - M * &par.Tc2;
    problem.add_negative_definite(
        "(7.43)",
        family::DECAY,
        he(PN.clone()) + Expr::identity(nz).scale(xi),
        margin,
    )?;
    let R =
        (P * &par.T1 - M * &par.T2h).right_mul(&d.Fbar) - Q.expr().left_mul(&d.Cbar.transpose());
    match beta {
        None => {
            problem.add_equality("(7.15) P T F = C̄ᵀ Q", family::MATCHING, R)?;
        }
        Some(b) => {
            let blk = BlockMatrix::with_sizes(&[nz, nfb])
                .names(&["e", "f"])
                .block(0, 0, Expr::identity(nz).scale(b))
                .block(0, 1, R)
                .block(1, 1, Expr::identity(nfb).scale(b));
            problem.add_positive_definite("(7.44)", family::MATCHING, blk, margin)?;
        }
    }
    if let Some((a, b)) = strip {
        let heN = he(PN);
        problem.add_negative_definite(
            "(7.67) Re λ < b",
            family::STRIP,
            heN.clone() - P.expr().scale(2.0 * b),
            margin,
        )?;
        problem.add_negative_definite(
            "(7.67) Re λ > a",
            family::STRIP,
            P.expr().scale(2.0 * a) - heN,
            margin,
        )?;
    }
    let nb = BlockMatrix::with_sizes(&[nz, k])
        .names(&["rows", "cols"])
        .block(0, 0, t.times_identity(nz))
        .block(0, 1, M.expr())
        .block(1, 1, t.times_identity(k));
    problem.add_positive_semidefinite("‖M‖ ≤ t", family::NORMALISATION, nb)?;
    problem.minimize(t.expr())?;
    Ok(Theorem72 {
        problem,
        P,
        M,
        Q,
        t,
    })
}

/// The observer a solved Theorem 7.2 gives: procedure A8–A9.
#[derive(Clone, Debug)]
pub struct ObserverDesign {
    /// The matrices of (7.7).
    pub obs: ObserverMatrices,
    /// W = P⁻¹C̄ᵀ.
    pub W: DMatrix<f64>,
    /// P.
    pub P: DMatrix<f64>,
    /// Q.
    pub Q: DMatrix<f64>,
    /// Γ_f = Z⁻¹QᵀC̄W (f̄̂ = Γ_f v_eq).
    pub Gf: DMatrix<f64>,
}

/// Gains from P, Q and Y (= P⁻¹M); errors if Z = QᵀC̄WQ is singular.
pub fn observer_from(
    d: &Descriptor,
    par: &Parametrisation,
    P: &DMatrix<f64>,
    Q: &DMatrix<f64>,
    Y: &DMatrix<f64>,
) -> Result<ObserverDesign, String> {
    let obs = par.observer(d, Y);
    let Pinv = P
        .clone()
        .try_inverse()
        .ok_or_else(|| "P is singular".to_string())?;
    let W = &Pinv * d.Cbar.transpose();
    let Z = Q.transpose() * &d.Cbar * &W * Q;
    let Zi = Z
        .clone()
        .try_inverse()
        .filter(|_| rank(&Z) == Z.nrows())
        .ok_or_else(|| {
            format!(
                "Z = QᵀC̄P⁻¹C̄ᵀQ is singular (rank {} < {}): the fault cannot be read from the equivalent injection (7.23)",
                rank(&Z),
                Z.nrows()
            )
        })?;
    let Gf = Zi * Q.transpose() * &d.Cbar * &W;
    Ok(ObserverDesign {
        obs,
        W,
        P: P.clone(),
        Q: Q.clone(),
        Gf,
    })
}

/// The strict-feedback form (7.55) read off (A, B) in the plant's coordinates: blocks of
/// m states, B_i the (i, i+1) block of A (i < r) or the last block of B.
pub fn strict_feedback(
    A: &DMatrix<f64>,
    B: &DMatrix<f64>,
    F: &DMatrix<f64>,
    D1: &DMatrix<f64>,
) -> Result<Backstepping, String> {
    let (n, m) = (A.nrows(), B.ncols());
    if m == 0 || n % m != 0 {
        return Err(format!(
            "the backstepping FTC needs the strict-feedback form (7.55): blocks of m = {m} states with invertible B_i, but n = {n} is not a multiple of m"
        ));
    }
    let r = n / m;
    let tol = 1e-9 * (A.amax() + B.amax()).max(1.0);
    let mut Ai = Vec::new();
    let mut Bi = Vec::new();
    let mut Fi = Vec::new();
    let mut Si = Vec::new();
    for i in 0..r {
        let rows = i * m;
        // Blocks right of i+1 must vanish.
        for j in (i + 2)..r {
            let blk = A.view((rows, j * m), (m, m));
            if blk.amax() > tol {
                return Err(format!(
                    "the plant is not in strict-feedback form (7.55): block A[{}, {}] is nonzero (x{} drives ẋ{} past the chain)",
                    i + 1,
                    j + 1,
                    j + 1,
                    i + 1
                ));
            }
        }
        let Bblk = if i + 1 < r {
            if B.view((rows, 0), (m, m)).amax() > tol {
                return Err(format!(
                    "the plant is not in strict-feedback form (7.55): the input enters block {} before the last",
                    i + 1
                ));
            }
            A.view((rows, (i + 1) * m), (m, m)).into_owned()
        } else {
            B.view((rows, 0), (m, m)).into_owned()
        };
        let Binv = Bblk
            .clone()
            .try_inverse()
            .filter(|_| rank(&Bblk) == m)
            .ok_or_else(|| {
                format!(
                    "the plant is not in strict-feedback form (7.55): B_{} = {:?} is singular",
                    i + 1,
                    Bblk.as_slice()
                )
            })?;
        Ai.push(Rows::from_matrix(
            &A.view((rows, 0), (m, (i + 1) * m)).into_owned(),
        ));
        Fi.push(Rows::from_matrix(
            &(&Binv * F.view((rows, 0), (m, F.ncols()))),
        ));
        Si.push(Rows::from_matrix(
            &(&Binv * D1.view((rows, 0), (m, D1.ncols()))),
        ));
        Bi.push(Rows::from_matrix(&Bblk));
    }
    Ok(Backstepping {
        m,
        A: Ai,
        B: Bi,
        F: Fi,
        S: Si,
        c: vec![],
        sigma: vec![],
        epsilon: vec![],
        theta: 0.0,
        reference: vec![],
    })
}

/// The linear part of the backstepping law (ρ-terms, f̂, d̂ and x_d zero), as a gain
/// u = K x: the certificate's closed loop A + BK. Computed by running the law on unit
/// vectors, so it checks the run-time recursion itself.
pub fn backstepping_linear_gain(bs: &Backstepping, n: usize) -> Result<DMatrix<f64>, String> {
    let law = crate::runtime::adaptive_loop::BacksteppingLaw::new(bs).map_err(|e| e.to_string())?;
    let m = bs.m;
    let mut K = DMatrix::zeros(m, n);
    let mut u = vec![0.0; m];
    let mut x = vec![0.0; n];
    let mut work = law.workspace();
    for j in 0..n {
        x.iter_mut().for_each(|v| *v = 0.0);
        x[j] = 1.0;
        law.linear(&x, &mut work, &mut u);
        for i in 0..m {
            K[(i, j)] = u[i];
        }
    }
    Ok(K)
}

/// The state-feedback fallback: (2.27) (min γ from the perturbation D₁ to x) with the
/// closed-loop poles confined to `adaptive.controller_region` (Lemma 1.3, dual form
/// He(AP + BX) − 2bP ≺ 0 ≺ He(AP + BX) − 2aP), then regularised as every other controller
/// design. Without the strip the min-γ point of the lateral aircraft put a pole at
/// −1.7e6 (measured), far beyond any sampling rate. Returns (K, γ, γ*).
fn state_feedback(
    ctx: &mut Ctx<'_>,
    ao: &AdaptiveOptions,
) -> Result<(DMatrix<f64>, f64, f64), DesignError> {
    let dm = ctx.dm;
    let step = "controller (2.27) with pole strip";
    let Cx = ctx.opts.cx(dm.n())?;
    let margin = ctx.opts.margin();
    let mut rsf = super::lmis::robust_state_feedback(step, &dm.A, &dm.B, &dm.D, None, &Cx, margin)
        .map_err(ctx.model(step))?;
    let (a, b) = (ao.controller_region.min_real, ao.controller_region.max_real);
    let w = he(&dm.A * rsf.P + &dm.B * rsf.X);
    let p = &mut rsf.problem;
    let add = |p: &mut Problem| -> Result<(), LmiError> {
        p.add_negative_definite(
            "Re λ < b",
            family::STRIP,
            w.clone() - rsf.P.expr().scale(2.0 * b),
            margin,
        )?;
        p.add_negative_definite(
            "Re λ > a",
            family::STRIP,
            rsf.P.expr().scale(2.0 * a) - w.clone(),
            margin,
        )?;
        Ok(())
    };
    add(p).map_err(ctx.model(step))?;
    let opt = ctx.solve(step, &rsf.problem)?;
    let g_opt = opt.scalar(rsf.gamma).map_err(ctx.model(step))?;
    let sol = ctx.regularised(step, &rsf.problem, &opt, rsf.gamma, rsf.P, rsf.X)?;
    let K = rsf.gain(&sol).map_err(ctx.model(step))?;
    let g = sol.scalar(rsf.gamma).map_err(ctx.model(step))?;
    Ok((K, g, g_opt))
}

/// The `adaptive-decoupling` design.
pub(super) fn design(ctx: &mut Ctx<'_>) -> Result<Design, DesignError> {
    let dm = ctx.dm;
    let ao = ctx.opts.adaptive.clone();
    ao.validate()
        .map_err(|(k, m)| ctx.unsupported(format!("option {k} {m}")))?;
    if dm.nonlinearity.is_some() {
        return Err(ctx.unsupported("the chapter 7 design is for linear models".into()));
    }
    let (d, mut notes) = descriptor(dm).map_err(|e| ctx.unsupported(e))?;
    let (n, m, p, nz) = (d.n, d.m, d.p, d.nz());
    let strip = ctx.opts.observer_region();
    let zeros = match checks::invariant_zeros(
        &dm.A,
        &hstack(&[&dm.F, &dm.D]),
        &dm.C,
        &hstack(&[&DMatrix::zeros(p, d.nf), &dm.D2]),
    ) {
        Zeros::Finite(z) => z,
        Zeros::Degenerate { .. } => vec![],
    };
    if let (Some((a, _)), None) = (strip, ao.beta) {
        if let Some(z) = zeros.iter().find(|z| z.re <= a) {
            return Err(ctx.unsupported(format!(
                "observer_region.min_real = {a} is at or right of the invariant zero {} of (A, [F D₁], C, [0 D₂]): \
                 with exact matching the zeros are modes of the certified error motion, so the strip must contain them; \
                 choose min_real < {:.4}, or relax the matching with adaptive.beta",
                fmt_complex(&[*z]),
                zeros.iter().map(|z| z.re).fold(f64::INFINITY, f64::min)
            )));
        }
    }
    if let (Some((_, b)), None) = (strip, ao.beta) {
        if let Some(z) = zeros.iter().find(|z| z.re >= b) {
            return Err(ctx.unsupported(format!(
                "observer_region.max_real = {b} is at or left of the invariant zero {} of (A, [F D₁], C, [0 D₂]): \
                 a matched sliding-mode observer (P T F = C̄ᵀQ) cannot certify a decay faster than its slowest invariant zero \
                 (the zeros are invariant under output injection); choose max_real > {:.4}, or relax the matching with adaptive.beta",
                fmt_complex(&[*z]),
                zeros.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max)
            )));
        }
    }
    let par = Parametrisation::new(&d);
    // Lemma 7.2: (𝒯₁, 𝒯₂ₙ) detectable, else no Y makes N Hurwitz.
    let undet = checks::pbh_failures(&par.Tc1, &par.Tc2, false, 0.0);
    if !undet.is_empty() {
        return Err(ctx.unsupported(format!(
            "Lemma 7.2 fails: (𝒯₁, 𝒯₂ₙ) is not detectable (modes {}), so no free matrix Y makes N Hurwitz",
            fmt_complex(&undet)
        )));
    }
    let step = "Theorem 7.2 (7.43)-(7.44)";
    let th =
        theorem_7_2(&d, &par, ao.xi, ao.beta, strip, ctx.opts.margin()).map_err(ctx.model(step))?;
    let sol: Solution = ctx.solve(step, &th.problem)?;
    let (P, Mv, Q) = {
        let mm = ctx.model(step);
        (
            sol.matrix(th.P).map_err(&mm)?,
            sol.matrix(th.M).map_err(&mm)?,
            sol.matrix(th.Q).map_err(&mm)?,
        )
    };
    let Y = P
        .clone()
        .try_inverse()
        .map(|Pi| Pi * &Mv)
        .ok_or_else(|| ctx.unsupported("the solver returned a singular P".into()))?;
    let od = observer_from(&d, &par, &P, &Q, &Y).map_err(|e| ctx.unsupported(e))?;

    // ---- Certificate (independent of the LMI) ----------------------------------------
    let sname = ctx.strategy.name().to_string();
    let cert = |what: &str, e| DesignError::Certificate {
        strategy: sname.clone(),
        what: what.into(),
        cause: e,
    };
    let res = residuals(&d, &od.obs);
    let scale = 1.0 + od.obs.N.amax() + od.obs.L.amax();
    let relation_residual = res.iter().fold(0.0f64, |a, v| a.max(*v)) / scale;
    if relation_residual > 1e-8 {
        return Err(ctx.unsupported(format!(
            "the recovered observer violates (7.10)-(7.12) by {res:?}: the error dynamics would depend on u or d"
        )));
    }
    let eN = crate::certificate::eigenvalues(&od.obs.N).map_err(|e| cert("observer N", e))?;
    let maxN = eN.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max);
    if maxN >= 0.0 {
        return Err(DesignError::Unstable {
            strategy: ctx.strategy.name().into(),
            max_real: maxN,
        });
    }
    if let Some((a, b)) = strip {
        if let Some(l) = eN.iter().find(|l| l.re <= a || l.re >= b) {
            return Err(ctx.unsupported(format!(
                "the observer pole {} lies outside the requested strip ({a}, {b})",
                fmt_complex(&[*l])
            )));
        }
    }
    let TF = &od.obs.T * &d.Fbar;
    let leak = &TF - &od.W * &od.Q;
    let leak_rel = leak.amax() / TF.amax().max(1e-300);
    if ao.beta.is_none() && leak_rel > 1e-6 {
        return Err(ctx.unsupported(format!(
            "the matching condition T F = W Q holds only to {leak_rel:.3e} (relative) at the solver's point"
        )));
    }
    let leak_sys =
        StateSpace::strictly_proper(od.obs.N.clone(), leak.clone(), DMatrix::identity(nz, nz))
            .map_err(|e| cert("fault leakage", e))?;
    let leak_hinf = match crate::certificate::hinf::hinf_norm(&leak_sys, &HinfOptions::default())
        .map_err(|e| cert("fault leakage", e))?
    {
        HinfNorm::Stable(v) => v.norm(),
        HinfNorm::Unstable {
            max_real_eigenvalue,
        } => {
            return Err(DesignError::Unstable {
                strategy: ctx.strategy.name().into(),
                max_real: max_real_eigenvalue,
            })
        }
    };

    // ---- Controller --------------------------------------------------------------------
    let sf = strict_feedback(&dm.A, &dm.B, &dm.F, &dm.D);
    let use_bs = match ao.controller.as_str() {
        "backstepping" => true,
        "state-feedback" => false,
        _ => sf.is_ok(),
    };
    let (controller, Acl, ctrl_note, mut gamma, gamma_optimal) = if use_bs {
        let mut bs = sf.map_err(|e| ctx.unsupported(e))?;
        let r = bs.A.len();
        bs.c = (0..r)
            .map(|i| AdaptiveOptions::per_block(&ao.c, i))
            .collect();
        bs.sigma = (0..r)
            .map(|i| AdaptiveOptions::per_block(&ao.sigma, i))
            .collect();
        bs.epsilon = (0..r)
            .map(|i| AdaptiveOptions::per_block(&ao.epsilon_c, i))
            .collect();
        bs.theta = ao.controller_smoothing_width;
        bs.reference = match &ao.reference {
            Some(v) if v.len() == m => v.clone(),
            Some(v) => {
                return Err(ctx.unsupported(format!(
                    "option adaptive.reference has {} entries, the first block has m = {m}",
                    v.len()
                )))
            }
            // Empty: the loop takes the plant's output setpoints when it is built.
            None => vec![],
        };
        let K = backstepping_linear_gain(&bs, n).map_err(|e| ctx.unsupported(e))?;
        let Acl = &dm.A + &dm.B * &K;
        (
            LoopController::Backstepping(bs),
            Acl,
            format!(
                "controller: adaptive backstepping (7.57)/(7.63) on {r} block(s) of {m}; reference x_d = {}",
                match &ao.reference {
                    Some(v) => format!("{v:?}"),
                    None => "the plant's output setpoints".into(),
                }
            ),
            BTreeMap::new(),
            BTreeMap::new(),
        )
    } else {
        let Bp = pinv(&dm.B);
        let (K, g, go) = match &ao.K {
            Some(rows) => {
                let K =
                    DMatrix::from_fn(rows.len(), rows.first().map_or(0, |r| r.len()), |i, j| {
                        rows[i][j]
                    });
                if K.shape() != (m, n) {
                    return Err(ctx.unsupported(format!(
                        "option adaptive.K is {}×{}, expected {m}×{n}",
                        K.nrows(),
                        K.ncols()
                    )));
                }
                (K, None, None)
            }
            None => {
                let c = state_feedback(ctx, &ao)?;
                (c.0, Some(c.1), Some(c.2))
            }
        };
        let mut gamma = BTreeMap::new();
        let mut gopt = BTreeMap::new();
        if let (Some(g), Some(go)) = (g, go) {
            gamma.insert("controller".to_string(), g);
            gopt.insert("controller".to_string(), go);
        }
        let Acl = &dm.A + &dm.B * &K;
        (
            LoopController::StateFeedback {
                K: Rows::from_matrix(&K),
                Kf: Rows::from_matrix(&(-(&Bp * &dm.F))),
                Kd: Rows::from_matrix(&(-(&Bp * &dm.D))),
            },
            Acl,
            "controller: state feedback u = K x̂ − B†F f̂ − B†D₁ d̂ (the matched case of Sect. 7.9)"
                .to_string(),
            gamma,
            gopt,
        )
    };
    let eC = crate::certificate::eigenvalues(&Acl).map_err(|e| cert("controller loop", e))?;
    let maxC = eC.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max);
    if maxC >= 0.0 {
        return Err(DesignError::Unstable {
            strategy: ctx.strategy.name().into(),
            max_real: maxC,
        });
    }
    notes.push(ctrl_note);

    // ---- Gains artifact -----------------------------------------------------------------
    let nfb = d.nfbar();
    let qnorm = od.Q.clone().singular_values().max();
    let sigma0 = ao.sigma0.unwrap_or(20.0 * qnorm);
    // d̂ = V_d [d̂₁; d̂₂]: d̂₁ are rows n.. of x̄̂, d̂₂ rows nf.. of f̄̂.
    let mut Dz = DMatrix::zeros(d.nd, nz);
    let mut Df = DMatrix::zeros(d.nd, nfb);
    for i in 0..d.nd {
        for j in 0..d.r {
            Dz[(i, n + j)] = d.Vd[(i, j)];
        }
        for j in d.r..d.nd {
            Df[(i, d.nf + j - d.r)] = d.Vd[(i, j)];
        }
    }
    let lg = AdaptiveLoopGains {
        kind: if d.general {
            "adaptive-smo-asuio (general case, Sect. 7.5)".into()
        } else {
            "adaptive-smo-asuio (special case, Sect. 7.4)".into()
        },
        N: Rows::from_matrix(&od.obs.N),
        J: Rows::from_matrix(&od.obs.J),
        L: Rows::from_matrix(&od.obs.L),
        W: Rows::from_matrix(&od.W),
        H: Rows::from_matrix(&od.obs.H),
        Cbar: Rows::from_matrix(&d.Cbar),
        Uy: Rows::from_matrix(&d.Uy),
        Gf: Rows::from_matrix(&od.Gf),
        Dz: Rows::from_matrix(&Dz),
        Df: Rows::from_matrix(&Df),
        sigma0,
        epsilon: ao.epsilon,
        tau: ao.tau,
        theta: ao.smoothing_width,
        controller,
    };
    let mut hinf = BTreeMap::new();
    hinf.insert("fault leakage f → e".to_string(), leak_hinf);
    let mut claimed = BTreeMap::new();
    claimed.insert(
        "fault leakage f → e".to_string(),
        if ao.beta.is_none() { 0.0 } else { f64::NAN },
    );
    let mut margin_map = BTreeMap::new();
    margin_map.insert("observer max Re λ(N)".to_string(), -maxN);
    margin_map.insert("controller max Re λ".to_string(), -maxC);
    notes.push(format!(
        "observer: eig(N) = {{{}}}, ‖Q‖ = {qnorm:.4}, σ₀ = {sigma0:.4} (dρ̂/dt = σ₀‖e_y‖), ‖TF̄ − WQ‖∞ gain = {leak_hinf:.3e}",
        fmt_complex(&eN)
    ));
    let certificate = CertificateReport {
        hurwitz: true,
        max_real_eigenvalue: maxN.max(maxC),
        hinf,
        claimed,
        margin: margin_map,
        robust: None,
        relation_residual,
        notes: vec![
            format!("(7.10)-(7.12) rebuilt from the gains: residuals {res:?} (the error dynamics contain neither u nor d nor ḋ)"),
            "N Hurwitz (and inside the requested strip), eigenvalues recomputed from the gains".into(),
            "fault leakage: H∞ norm of (N, TF̄ − WQ, I) by the Hamiltonian method (0 with exact matching)".into(),
            "controller: the linear part of the law (ρ-terms, estimates and reference zero) closes a Hurwitz loop with the plant".into(),
        ],
    };
    gamma.insert("xi".to_string(), ao.xi);
    if let Some(b) = ao.beta {
        gamma.insert("beta".to_string(), b);
    }
    let mut eigenvalues = BTreeMap::new();
    eigenvalues.insert("controller".to_string(), eigs(&Acl));
    eigenvalues.insert("observer".to_string(), eigs(&od.obs.N));
    notes.append(&mut ctx.notes);
    let statuses = ctx
        .solved
        .iter()
        .map(|s| format!("{}: {}", s.step, s.info.status))
        .collect();
    let (K_read, Kf_read) = match &lg.controller {
        LoopController::StateFeedback { K, Kf, .. } => (K.clone(), Kf.clone()),
        LoopController::Backstepping(bs) => (
            Rows::from_matrix(&backstepping_linear_gain(bs, n).map_err(|e| ctx.unsupported(e))?),
            Rows::from_matrix(&DMatrix::zeros(m, d.nf)),
        ),
    };
    let gains = Gains {
        provenance: Provenance {
            plant: ctx.plant.clone(),
            plant_fingerprint: dm.fingerprint(),
            options_fingerprint: ctx.opts.fingerprint(),
            strategy: ctx.strategy.name().into(),
            solver: "clarabel 0.11 (PSD triangle cones, qdldl)".into(),
            solver_status: statuses,
            gamma: gamma.clone(),
            certificate: CertificateRecord {
                hurwitz: certificate.hurwitz,
                max_real_eigenvalue: certificate.max_real_eigenvalue,
                hinf: certificate.hinf.clone(),
                claimed: certificate.claimed.clone(),
                notes: certificate.notes.clone(),
            },
            generator: generator(),
        },
        observer: ObserverGains {
            kind: lg.kind.clone(),
            N: lg.N.clone(),
            G: lg.J.clone(),
            L: lg.L.clone(),
            H: lg.H.clone(),
            state_rows: (0..n).collect(),
            fault_rows: vec![],
            sensor_fault_rows: vec![],
            Ng: None,
        },
        controller: ControllerGains {
            K: K_read,
            Kf: Kf_read,
            sliding: None,
        },
        loop_settings: Default::default(),
        pitch: None,
        smc: None,
        adaptive: Some(lg),
    };
    Ok(ctx.certified(gains, gamma, gamma_optimal, certificate, eigenvalues, notes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use plants::models::builtin;

    #[test]
    fn parametrisation_satisfies_the_matrix_equations_for_any_y() {
        for plant in ["dc-motor-tracking", "lateral-aircraft"] {
            let dm = builtin(plant).unwrap().design_model();
            let (d, _) = descriptor(&dm).unwrap();
            let par = Parametrisation::new(&d);
            let (c1, c2) = par.y_cols();
            let mut rng = crate::lmi::testbed::SeededRng::new(7);
            for _ in 0..5 {
                let Y = rng.normal_matrix(d.nz(), c1 + c2) * 3.0;
                let o = par.observer(&d, &Y);
                let r = residuals(&d, &o);
                assert!(r.iter().all(|v| *v < 1e-9), "{plant}: {r:?}");
            }
        }
    }

    #[test]
    fn strict_feedback_form_of_the_dc_motor() {
        let dm = builtin("dc-motor-tracking").unwrap().design_model();
        let bs = strict_feedback(&dm.A, &dm.B, &dm.F, &dm.D).unwrap();
        assert_eq!(bs.A.len(), 2);
        // A₁ = −B₀/J, B₁ = K_m/J, F₁ = 0, S₁ = 0.1/B₁; B₂ = 1/L_a, F₂ = 1, S₂ = 0.1 L_a.
        assert!((bs.A[0].0[0][0] + 0.3 / 0.1352).abs() < 1e-12);
        assert!((bs.B[0].0[0][0] - 0.6 / 0.1352).abs() < 1e-12);
        assert!(bs.F[0].0[0][0].abs() < 1e-15);
        assert!((bs.S[0].0[0][0] - 0.1 / (0.6 / 0.1352)).abs() < 1e-12);
        assert!((bs.B[1].0[0][0] - 20.0).abs() < 1e-12);
        assert!((bs.F[1].0[0][0] - 1.0).abs() < 1e-12);
        assert!((bs.S[1].0[0][0] - 0.005).abs() < 1e-12);
        let ac = builtin("lateral-aircraft").unwrap().design_model();
        let e = strict_feedback(&ac.A, &ac.B, &ac.F, &ac.D).unwrap_err();
        assert!(
            e.contains("multiple of m") && e.contains("strict-feedback"),
            "{e}"
        );
    }
}
