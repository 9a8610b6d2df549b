//! The integration strategies of chapters 2–4 as functions from a plant's design model
//! plus options to gains, a report and an independent certificate.
//!
//! - **nominal**: Luenberger state observer (2.24 on the plain state) and robust
//!   state-feedback controller (2.27), designed separately, no FE or compensation;
//! - **separated** (Sect. 2.4.2): augmented observer (ALSO) on [x; f] (order 1 by
//!   default) by (2.24) and the controller by (2.27), designed independently,
//!   `u = K x̂ − B†F f̂`;
//! - **sequential** (ch. 3, Algorithm 3.1): controller first (3.43), then the observer with
//!   the controller fixed (3.44) on [x; f; ḟ];
//! - **iterative** (ch. 4, Algorithm 4.1): ASUIO on [x; f; ḟ], baseline K₀ (Lemma 4.2),
//!   then alternating P1 (observer) / P2 (controller) on (4.31) until |γ⁽ʲ⁾ − γ⁽ʲ⁻¹⁾| < ε.
//!
//! Every min-γ synthesis is followed by the feasibility.md recipe: γ fixed at
//! (1 + slack)·γ* and the Lyapunov variable pushed away from singularity, because the
//! optimum sits where K = X P⁻¹ (or L = Q⁻¹Y) is huge or even destabilising. The report
//! gives both γ* (`gamma_optimal`) and the bound the returned gains satisfy (`gamma`).
//!
//! Certificates: the composite loop (plant + observer + law, [`super::composite`]) rebuilt
//! from the gains must be Hurwitz; each bound the design claims (controller and observer
//! H∞ norms) is checked by the Hamiltonian method; robust stability is sampled at
//! ΔA = M𝓕N for 𝓕 = ±I and random ‖𝓕‖ = 1. A failed certificate is an error.
#![allow(non_snake_case)]

use super::augment::{compensation_gain, Augmented};
use super::composite::{composite, LoopMatrices};
use super::lmis::{self, IterationData, Uncertainty};
use super::options::{DesignOptions, OptionsError};
use crate::certificate::{self, CertificateError, HinfOptions, StateSpace};
use crate::gains::{CertificateRecord, ControllerGains, Gains, ObserverGains, Provenance, Rows};
use crate::lmi::{
    regularise, Expr, LmiError, MatVar, Problem, Quality, Regulariser, Solution, SolveError,
    SolveInfo, SolverSettings,
};
use nalgebra::DMatrix;
use plants::design::DesignModel;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::time::Instant;

/// The strategies of this module.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    /// Separate observer and controller, no fault estimation.
    Nominal,
    /// Separated FE/FTC (Sect. 2.4.2).
    Separated,
    /// Sequential integration (ch. 3).
    Sequential,
    /// Iterative integration (ch. 4).
    Iterative,
    /// Simultaneous integration (ch. 9 for Lipschitz nonlinear models).
    Simultaneous,
    /// Fault-tolerant pitch control with component-fault shape estimation (ch. 8).
    PitchFtc,
    /// Chapter 5, Theorem 5.2: reduced-order ASUIO + state-feedback adaptive sliding mode.
    SimultaneousState,
    /// Chapter 5, Theorem 5.3: full-order ASUIO + output-feedback adaptive sliding mode.
    SimultaneousOutput,
    /// Chapter 6: robust decoupling, two phases iterated by Algorithm 6.1.
    RobustDecoupling,
    /// Chapter 7: adaptive sliding-mode ASUIO on the descriptor form + adaptive
    /// backstepping FTC.
    AdaptiveDecoupling,
}

impl Strategy {
    /// All strategy names, in the book's order.
    pub const NAMES: &'static [&'static str] = &[
        "nominal",
        "separated",
        "sequential",
        "iterative",
        "simultaneous",
        "pitch-ftc",
        "simultaneous-state",
        "simultaneous-output",
        "robust-decoupling",
        "adaptive-decoupling",
    ];

    /// Parse a name.
    pub fn parse(s: &str) -> Option<Strategy> {
        Some(match s {
            "nominal" => Strategy::Nominal,
            "separated" => Strategy::Separated,
            "sequential" => Strategy::Sequential,
            "iterative" => Strategy::Iterative,
            "simultaneous" => Strategy::Simultaneous,
            "pitch-ftc" => Strategy::PitchFtc,
            "simultaneous-state" => Strategy::SimultaneousState,
            "simultaneous-output" => Strategy::SimultaneousOutput,
            "robust-decoupling" => Strategy::RobustDecoupling,
            "adaptive-decoupling" => Strategy::AdaptiveDecoupling,
            _ => return None,
        })
    }

    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Nominal => "nominal",
            Strategy::Separated => "separated",
            Strategy::Sequential => "sequential",
            Strategy::Iterative => "iterative",
            Strategy::Simultaneous => "simultaneous",
            Strategy::PitchFtc => "pitch-ftc",
            Strategy::SimultaneousState => "simultaneous-state",
            Strategy::SimultaneousOutput => "simultaneous-output",
            Strategy::RobustDecoupling => "robust-decoupling",
            Strategy::AdaptiveDecoupling => "adaptive-decoupling",
        }
    }
}

impl fmt::Display for Strategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a design failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DesignError {
    /// Bad options.
    #[error("design options: {0}")]
    Options(#[from] OptionsError),
    /// The plant does not fit the strategy.
    #[error("strategy {strategy} cannot be applied to plant {plant}: {reason}")]
    Unsupported {
        /// Strategy.
        strategy: String,
        /// Plant.
        plant: String,
        /// Why.
        reason: String,
    },
    /// An LMI could not be written down.
    #[error("{strategy} design, {step}: {cause}")]
    Model {
        /// Strategy.
        strategy: String,
        /// Which step.
        step: String,
        /// Cause.
        cause: LmiError,
    },
    /// A solve failed (infeasible, inaccurate, ...): no gains.
    #[error("{strategy} design, {step}: {cause}")]
    Solve {
        /// Strategy.
        strategy: String,
        /// Which step.
        step: String,
        /// Cause.
        cause: Box<SolveError>,
    },
    /// The independent certificate failed: the gains are rejected.
    #[error("{strategy} design rejected: certificate of {what} failed: {cause}")]
    Certificate {
        /// Strategy.
        strategy: String,
        /// What was checked.
        what: String,
        /// Cause.
        cause: CertificateError,
    },
    /// The composite loop rebuilt from the gains is not stable.
    #[error("{strategy} design rejected: the composite closed loop is not Hurwitz (max Re λ = {max_real:.4e})")]
    Unstable {
        /// Strategy.
        strategy: String,
        /// max Re λ.
        max_real: f64,
    },
}

/// One LMI solve of a design, kept for export to outside peers and for benchmarks.
#[derive(Clone, Debug)]
pub struct SolvedProblem {
    /// Which step (`controller`, `controller (regularised)`, `observer`, `P1 j=3`, ...).
    pub step: String,
    /// The problem as solved.
    pub problem: Problem,
    /// Optimal objective.
    pub objective: f64,
    /// Solve quality.
    pub quality: Quality,
    /// Statistics.
    pub info: SolveInfo,
    /// The smallest slack of the positive-definiteness constraints (Lyapunov matrices, Λ)
    /// at the solution: ≈ 0 means the optimum lies on the boundary, i.e. the strict
    /// problem's infimum is not attained (min-γ syntheses that need unbounded gain).
    pub positivity_slack: f64,
    /// Every constraint evaluated at the solution (the solve's reports), e.g. for the scale
    /// of a normalised Lyapunov variable (λ_max(P) − 1 of P ⪰ I).
    pub constraints: Vec<crate::lmi::ConstraintReport>,
}

/// A solve, in the report.
#[derive(Clone, Debug, Serialize)]
pub struct SolveRecord {
    /// Step.
    pub step: String,
    /// Clarabel status.
    pub status: String,
    /// Objective.
    pub objective: f64,
    /// IPM iterations.
    pub iterations: u32,
    /// Solve time, s.
    pub solve_time_s: f64,
    /// Smallest constraint slack at the solution (recomputed).
    pub min_slack: f64,
}

/// One iteration of Algorithm 4.1.
#[derive(Clone, Debug, Serialize)]
pub struct IterationRecord {
    /// j.
    pub j: usize,
    /// γ⁽ʲ⁾ (P2).
    pub gamma: f64,
    /// β₁ … β₅ (P1).
    pub betas: Vec<f64>,
    /// |γ⁽ʲ⁾ − γ⁽ʲ⁻¹⁾|.
    pub change: f64,
}

/// Robust-stability samples of the composite loop.
#[derive(Clone, Debug, Serialize)]
pub struct RobustCheck {
    /// Samples of 𝓕 tried (±I and random ‖𝓕‖₂ = 1).
    pub samples: usize,
    /// How many gave a Hurwitz composite loop.
    pub stable: usize,
    /// The largest max Re λ over the samples.
    pub worst_max_real_eigenvalue: f64,
}

/// The certificate section of a report.
#[derive(Clone, Debug, Serialize)]
pub struct CertificateReport {
    /// The nominal composite loop is Hurwitz.
    pub hurwitz: bool,
    /// Its max Re λ.
    pub max_real_eigenvalue: f64,
    /// H∞ norms computed independently (Hamiltonian method): `composite` (d̄ → [C_x x; C_e e]),
    /// and every claimed subsystem bound by name.
    pub hinf: BTreeMap<String, f64>,
    /// The bounds the design claims.
    pub claimed: BTreeMap<String, f64>,
    /// claimed − computed.
    pub margin: BTreeMap<String, f64>,
    /// Robust samples (with uncertainty data).
    pub robust: Option<RobustCheck>,
    /// How far the observer's gain relations are from holding (0 for exact relations).
    pub relation_residual: f64,
    /// What was checked, in words.
    pub notes: Vec<String>,
}

/// What `design --json` prints.
#[derive(Clone, Debug, Serialize)]
pub struct DesignReport {
    /// Strategy.
    pub strategy: String,
    /// Plant.
    pub plant: String,
    /// `certified` (a failed design is an error, not a report).
    pub status: String,
    /// Every γ the returned gains are designed to (the fixed γ of the regularised solves).
    pub gamma: BTreeMap<String, f64>,
    /// The min-γ optima before regularisation.
    pub gamma_optimal: BTreeMap<String, f64>,
    /// The certificate.
    pub certificate: CertificateReport,
    /// Every solve.
    pub solves: Vec<SolveRecord>,
    /// Iterations (iterative strategy).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub iterations: Vec<IterationRecord>,
    /// Λ of sequential step 2 (β₁ … β₅).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda: Option<Vec<f64>>,
    /// Eigenvalues [re, im] of the controller loop (A + BK), the observer (N) and the
    /// composite loop.
    pub eigenvalues: BTreeMap<String, Vec<[f64; 2]>>,
    /// Wall time of the design, s.
    pub design_time_s: f64,
    /// Notes.
    pub notes: Vec<String>,
}

/// A finished design.
#[derive(Clone, Debug)]
pub struct Design {
    /// The artifact.
    pub gains: Gains,
    /// The report.
    pub report: DesignReport,
    /// Every solve, for export.
    pub problems: Vec<SolvedProblem>,
}

/// The smallest level μ of the P1 observer sub-block at this baseline
/// ([`lmis::iterative_observer_level`]; P1 is feasible iff μ < 1), formatted for notes and
/// errors.
fn observer_level(ctx: &mut Ctx<'_>, d: &IterationData<'_>, P0: &DMatrix<f64>, g0: f64) -> String {
    let step = format!("P1 j=1 observer sub-block level at γ₀ = {g0:.4e}");
    let Ok(l) = lmis::iterative_observer_level(d, P0, g0) else {
        return "not computed".into();
    };
    ctx.export(&step, &l.problem);
    match l.problem.solve(&ctx.settings) {
        Ok(s) => {
            ctx.record(&step, &l.problem, &s);
            s.scalar(l.mu)
                .map_or("not computed".into(), |m| format!("{m:.4}"))
        }
        Err(e) => format!("not computed ({e})"),
    }
}

/// P1 (4.31) regularised: the observer step's Σβ optimum leaves the ASUIO gains unbounded
/// (motivating example: H up to 1.5e3, L up to 4.8e5, an observer pole at −2.6e5 rad/s),
/// the same phenomenon as the min-γ syntheses, so the feasibility.md recipe is applied to it
/// with Σβ in the role of γ: Σβ ≤ (1 + slack)·Σβ* (Σβ* from `opt`), then
/// 1. maximise λ_min(Q) subject to Q ⪯ 10·max(λ_max(Q*), 1)·I;
/// 2. keep Q ⪰ ½t₁·I and minimise ‖X‖ + ‖Y‖, so ‖H‖ = ‖Q⁻¹X‖ ≤ 2‖X‖/t₁ and
///    ‖L₁‖ = ‖Q⁻¹Y‖ ≤ 2‖Y‖/t₁ are as small as the bound allows.
///
/// The design applies it to the last P1 only, and only when its Q is near-singular
/// ([`P1_NEAR_SINGULAR`]); the observer gains come from that P1 alone.
///
/// Prop. 2 does not use the optimality of Σβ: P2 at iteration j is feasible at
/// (M = 0, P⁽ʲ⁻¹⁾, γ⁽ʲ⁻¹⁾) for *any* point (Q, X, Y, Λ) feasible for P1 (P1 is (4.31) at
/// exactly those values), so γ⁽ʲ⁾ ≤ γ⁽ʲ⁻¹⁾ holds for the regularised point, which meets
/// every constraint of P1 (the stages only add constraints). Likewise P1 of iteration
/// j + 1 accepts the (Q, X, Y, Λ) of iteration j, since with K_known + M⁽ʲ⁾P⁽ʲ⁾⁻¹ and M = 0
/// (4.31) is the matrix P2 made negative definite. A stage that fails or returns a point
/// violating a constraint is dropped (the previous point is kept, with a note), as in
/// [`Ctx::regularised_at`]; `None` when stage 1 already fails (the min-Σβ point stays).
fn regularised_p1(
    ctx: &mut Ctx<'_>,
    step: &str,
    p1: &lmis::IterativeObserverStep,
    opt: &Solution,
) -> Result<Option<Solution>, DesignError> {
    let sum = |p1: &lmis::IterativeObserverStep| {
        p1.betas
            .iter()
            .skip(1)
            .fold(p1.betas[0].expr(), |acc, b| acc + b.expr())
    };
    let mut s_opt = 0.0;
    for b in &p1.betas {
        s_opt += opt.scalar(*b).map_err(ctx.model(step))?;
    }
    let target = (1.0 + ctx.opts.slack()) * s_opt;
    let q_star = opt.matrix(p1.Q).map_err(ctx.model(step))?;
    let cap = 10.0 * q_star.symmetric_eigenvalues().max().max(1.0);
    let k = p1.Q.rows();
    let strategy = ctx.strategy.name().to_string();
    let model = |e: LmiError| DesignError::Model {
        strategy: strategy.clone(),
        step: format!("{step} (regularised)"),
        cause: e,
    };
    let mut capped = p1.problem.clone();
    capped.set_name(&format!("{} (regularised)", p1.problem.name()));
    capped
        .add_scalar_inequality(
            "Σβ ≤ (1 + slack)·Σβ*",
            crate::lmi::FAMILY_REGULARISATION,
            sum(p1),
            crate::lmi::Inequality::LessEq,
            target,
        )
        .map_err(model)?;
    capped
        .add_positive_semidefinite(
            "Q ⪯ cap·I",
            crate::lmi::FAMILY_REGULARISATION,
            Expr::from(DMatrix::identity(k, k) * cap) - p1.Q.expr(),
        )
        .map_err(model)?;
    let mut s1 = capped.clone();
    let t = s1.scalar("regularisation t").map_err(model)?;
    s1.add_positive_semidefinite(
        "Q ⪰ t·I",
        crate::lmi::FAMILY_REGULARISATION,
        p1.Q.expr() - t.times_identity(k),
    )
    .map_err(model)?;
    s1.maximize(t).map_err(model)?;
    let stage1 = match s1.solve(&ctx.settings) {
        Ok(s) if usable_stage(&s) => s,
        Ok(s) => {
            ctx.notes.push(format!(
                "{step}: regularisation stage 1 returned {:?} with a constraint violated (min slack {:.3e}); using the min-Σβ solution",
                s.quality,
                s.min_slack()
            ));
            return Ok(None);
        }
        Err(e) => {
            ctx.notes.push(format!(
                "{step}: regularisation stage 1 failed ({e}); using the min-Σβ solution"
            ));
            return Ok(None);
        }
    };
    ctx.record(&format!("{step} (regularised, stage 1)"), &s1, &stage1);
    let t1 = stage1.scalar(t).map_err(model)?;
    let mut s2 = capped;
    s2.add_positive_semidefinite(
        "Q ⪰ ½t₁·I",
        crate::lmi::FAMILY_REGULARISATION,
        p1.Q.expr() - Expr::from(DMatrix::identity(k, k) * (0.5 * t1)),
    )
    .map_err(model)?;
    let mut norm_terms = Vec::new();
    for (name, v) in [("X", p1.X), ("Y", p1.Y)] {
        let tv = s2
            .scalar(&format!("regularisation t_{name}"))
            .map_err(model)?;
        let m = crate::lmi::BlockMatrix::new(2)
            .block(0, 0, tv.times_identity(v.rows()))
            .block(0, 1, v)
            .block(1, 1, tv.times_identity(v.cols()));
        s2.add_positive_semidefinite(
            &format!("‖{name}‖ ≤ t_{name}"),
            crate::lmi::FAMILY_REGULARISATION,
            m,
        )
        .map_err(model)?;
        norm_terms.push(tv);
    }
    s2.minimize(norm_terms[0].expr() + norm_terms[1].expr())
        .map_err(model)?;
    match s2.solve(&ctx.settings) {
        Ok(s) if usable_stage(&s) => {
            ctx.record(&format!("{step} (regularised, stage 2)"), &s2, &s);
            Ok(Some(s))
        }
        Ok(s) => {
            ctx.notes.push(format!(
                "{step}: regularisation stage 2 returned {:?} with a constraint violated (min slack {:.3e}); using stage 1",
                s.quality,
                s.min_slack()
            ));
            Ok(Some(stage1))
        }
        Err(e) => {
            ctx.notes.push(format!(
                "{step}: regularisation stage 2 failed ({e}); using stage 1"
            ));
            Ok(Some(stage1))
        }
    }
}

/// The min-Σβ point of the last P1 is regularised ([`regularised_p1`]) when
/// λ_min(Q)/λ_max(Q) is below this: the optimum then lies on the boundary of Q ≻ 0 and the
/// observer gains Q⁻¹X, Q⁻¹Y are unbounded (measured: 5e-11 on the motivating example, gains
/// up to 3e7; 1.1e-3 on the aircraft, gains ≈ 10).
const P1_NEAR_SINGULAR: f64 = 1e-6;

/// P2 of iteration j redone with the regularised P1 point (`reg`, solved at K_known =
/// `d.K_known`, P⁽ʲ⁻¹⁾ and γ⁽ʲ⁻¹⁾ = `g_prev`): returns the controller K, the γ it is designed
/// to and the observer's (Q, X, Y). By Prop. 2 (M = 0, P⁽ʲ⁻¹⁾, γ⁽ʲ⁻¹⁾) is feasible for this
/// P2, so γ ≤ γ⁽ʲ⁻¹⁾, i.e. at most the last |Δγ| above the min-Σβ path's γ⁽ʲ⁾. If the solver
/// fails or returns a larger γ, K_known itself is kept: (4.31) holds at M = 0 with γ⁽ʲ⁻¹⁾
/// because `reg` is feasible for P1.
#[allow(clippy::type_complexity)]
fn controller_after_regularised_p1(
    ctx: &mut Ctx<'_>,
    notes: &mut Vec<String>,
    d: &IterationData<'_>,
    p1: &lmis::IterativeObserverStep,
    reg: &Solution,
    g_prev: f64,
    j: usize,
) -> Result<
    (
        DMatrix<f64>,
        f64,
        (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>),
    ),
    DesignError,
> {
    let s1 = format!("P1 j={j} (regularised)");
    let Q = reg.matrix(p1.Q).map_err(ctx.model(&s1))?;
    let X = reg.matrix(p1.X).map_err(ctx.model(&s1))?;
    let Y = reg.matrix(p1.Y).map_err(ctx.model(&s1))?;
    let mut b = [0.0; 5];
    for (bi, v) in b.iter_mut().zip(&p1.betas) {
        *bi = reg.scalar(*v).map_err(ctx.model(&s1))?;
    }
    let s2 = format!("P2 j={j} (after the regularised P1)");
    let kept = |why: String, notes: &mut Vec<String>| {
        notes.push(format!(
            "{s2}: {why}; kept K_known of iteration {} with γ = {g_prev:.6} ((4.31) holds there at M = 0)",
            j.saturating_sub(1)
        ));
    };
    if at_gamma_floor(g_prev, ctx.opts.gamma_floor()) {
        kept("not solved, γ⁽ʲ⁻¹⁾ is at the γ floor".into(), notes);
        return Ok((d.K_known.clone(), g_prev, (Q, X, Y)));
    }
    let p2 = lmis::iterative_controller_step(d, &Q, &X, &Y, b).map_err(ctx.model(&s2))?;
    ctx.export(&s2, &p2.problem);
    let keeps = format!(
        "kept K_known of iteration {} with γ = {g_prev:.6} ((4.31) holds there at M = 0)",
        j.saturating_sub(1)
    );
    if let Some((g, Pj, Mj)) = solve_p2(ctx, notes, &p2, &s2, &s2, &keeps, g_prev)? {
        let Pinv = Pj
            .try_inverse()
            .ok_or_else(|| ctx.model(&s2)(LmiError::Invalid("P singular".into())))?;
        notes.push(format!(
            "observer from P1 of iteration {j} regularised (Σβ ≤ (1 + slack)·Σβ*, then max λ_min(Q), min ‖X‖ + ‖Y‖); its P2 gives γ = {g:.6} (≤ γ⁽ʲ⁻¹⁾ = {g_prev:.6})"
        ));
        return Ok((d.K_known + Mj * Pinv, g, (Q, X, Y)));
    }
    Ok((d.K_known.clone(), g_prev, (Q, X, Y)))
}

/// Solve P2 (recorded as step `s2`): `(γ⁽ʲ⁾, P⁽ʲ⁾, M⁽ʲ⁾)` if accepted. Prop. 2:
/// (M = 0, P⁽ʲ⁻¹⁾, γ⁽ʲ⁻¹⁾) is feasible for P2, so γ⁽ʲ⁾ ≤ γ⁽ʲ⁻¹⁾. A solver that stalls (γ
/// tiny against β ~ 1e5 is badly scaled) may return a worse point or fail; then `None`,
/// with a note "`what` returned … / failed …; `keeps`" saying what the caller keeps.
#[allow(clippy::type_complexity)]
fn solve_p2(
    ctx: &mut Ctx<'_>,
    notes: &mut Vec<String>,
    p2: &lmis::IterativeControllerStep,
    s2: &str,
    what: &str,
    keeps: &str,
    g_prev: f64,
) -> Result<Option<(f64, DMatrix<f64>, DMatrix<f64>)>, DesignError> {
    match p2.problem.solve(&ctx.settings) {
        Ok(sol2) => {
            ctx.record(s2, &p2.problem, &sol2);
            let g = sol2.scalar(p2.gamma).map_err(ctx.model(s2))?;
            if g <= g_prev {
                let Pj = sol2.matrix(p2.P).map_err(ctx.model(s2))?;
                let Mj = sol2.matrix(p2.M).map_err(ctx.model(s2))?;
                Ok(Some((g, Pj, Mj)))
            } else {
                notes.push(format!(
                    "{what} returned γ = {g:.6} > γ⁽ʲ⁻¹⁾ = {g_prev:.6} ({}); {keeps}",
                    sol2.info.status
                ));
                Ok(None)
            }
        }
        Err(
            e @ (SolveError::NumericalInaccuracy { .. }
            | SolveError::IterationLimit { .. }
            | SolveError::Infeasible { .. }),
        ) => {
            notes.push(format!("{what} failed ({e}); {keeps}"));
            Ok(None)
        }
        Err(e) => Err(DesignError::Solve {
            strategy: ctx.strategy.name().into(),
            step: s2.into(),
            cause: Box::new(e),
        }),
    }
}

/// Whether the iterative strategy's γ⁽ʲ⁻¹⁾ sits at the γ floor (`DesignOptions::gamma_floor`,
/// where the regularised baseline is fixed when its min-γ optimum is below it): P2 is then
/// not solved, since it could only push γ below the floor.
fn at_gamma_floor(g_prev: f64, floor: f64) -> bool {
    g_prev <= floor * (1.0 + 1e-9)
}

/// P1 (4.31) of the first iteration with this baseline (exported first): its solution if
/// it is solvable (the design's P1 j=1, recorded by the caller's first iteration, so it is
/// solved once), `None` if not.
fn p1_feasible(
    ctx: &mut Ctx<'_>,
    d: &IterationData<'_>,
    P0: &DMatrix<f64>,
    g0: f64,
) -> Result<Option<(lmis::IterativeObserverStep, Solution)>, DesignError> {
    let p1 = lmis::iterative_observer_step(d, P0, g0).map_err(ctx.model("P1 j=1"))?;
    ctx.export(&format!("P1 j=1 at γ₀ = {g0:.4e}"), &p1.problem);
    match p1.problem.solve(&ctx.settings) {
        Ok(sol) => Ok(Some((p1, sol))),
        Err(
            SolveError::Infeasible { .. }
            | SolveError::NumericalInaccuracy { .. }
            | SolveError::IterationLimit { .. },
        ) => Ok(None),
        Err(e) => Err(DesignError::Solve {
            strategy: ctx.strategy.name().into(),
            step: "P1 j=1".into(),
            cause: Box::new(e),
        }),
    }
}

pub(super) struct Ctx<'a> {
    pub(super) notes: Vec<String>,
    pub(super) export_dir: Option<std::path::PathBuf>,
    pub(super) exported: usize,
    pub(super) strategy: Strategy,
    pub(super) plant: String,
    pub(super) dm: &'a DesignModel,
    pub(super) opts: &'a DesignOptions,
    pub(super) settings: SolverSettings,
    pub(super) unc: Option<Uncertainty>,
    pub(super) solved: Vec<SolvedProblem>,
}

impl Ctx<'_> {
    /// The certified design of a strategy without Algorithm 4.1's iterations or Λ: its
    /// report (every solve recorded so far; `design_time_s` is set by [`design_with`]) and
    /// the problems it solved, taken out of the context.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn certified(
        &mut self,
        gains: Gains,
        gamma: BTreeMap<String, f64>,
        gamma_optimal: BTreeMap<String, f64>,
        certificate: CertificateReport,
        eigenvalues: BTreeMap<String, Vec<[f64; 2]>>,
        notes: Vec<String>,
    ) -> Design {
        let report = DesignReport {
            strategy: self.strategy.name().into(),
            plant: self.plant.clone(),
            status: "certified".into(),
            gamma,
            gamma_optimal,
            certificate,
            solves: solve_records(&self.solved),
            iterations: vec![],
            lambda: None,
            eigenvalues,
            design_time_s: 0.0,
            notes,
        };
        Design {
            gains,
            report,
            problems: std::mem::take(&mut self.solved),
        }
    }

    pub(super) fn model(&self, step: &str) -> impl Fn(LmiError) -> DesignError + '_ {
        let (s, st) = (self.strategy.name().to_string(), step.to_string());
        move |e| DesignError::Model {
            strategy: s.clone(),
            step: st.clone(),
            cause: e,
        }
    }

    /// Write the problem in the neutral JSON form if an export directory is set (before
    /// solving, so failing problems can be handed to an outside solver too).
    pub(super) fn export(&mut self, step: &str, problem: &Problem) {
        if let Some(dir) = &self.export_dir {
            self.exported += 1;
            let safe: String = step
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect();
            let path = dir.join(format!("{:03}-{safe}.json", self.exported));
            if let Err(e) =
                std::fs::create_dir_all(dir).and_then(|_| std::fs::write(&path, problem.to_json()))
            {
                tracing::warn!("cannot export {}: {e}", path.display());
            }
        }
    }

    pub(super) fn solve(&mut self, step: &str, problem: &Problem) -> Result<Solution, DesignError> {
        self.export(step, problem);
        let sol = problem
            .solve(&self.settings)
            .map_err(|e| DesignError::Solve {
                strategy: self.strategy.name().into(),
                step: step.into(),
                cause: Box::new(e),
            })?;
        self.record(step, problem, &sol);
        Ok(sol)
    }

    pub(super) fn record(&mut self, step: &str, problem: &Problem, sol: &Solution) {
        self.solved.push(SolvedProblem {
            step: step.into(),
            problem: problem.clone(),
            objective: sol.objective,
            quality: sol.quality,
            info: sol.info.clone(),
            positivity_slack: sol
                .constraints
                .iter()
                .filter(|c| c.kind == crate::lmi::ConstraintKind::PositiveDefinite)
                .map(|c| c.slack)
                .fold(f64::INFINITY, f64::min),
            constraints: sol.constraints.clone(),
        });
    }

    /// Re-solve with γ fixed at max((1 + slack)·γ*, γ_floor): see [`Ctx::regularised_at`].
    pub(super) fn regularised(
        &mut self,
        step: &str,
        problem: &Problem,
        opt: &Solution,
        gamma: crate::lmi::ScalarVar,
        lyap: MatVar,
        gain: MatVar,
    ) -> Result<Solution, DesignError> {
        let g_opt = opt.scalar(gamma).map_err(self.model(step))?;
        let target = ((1.0 + self.opts.slack()) * g_opt).max(self.opts.gamma_floor());
        self.regularised_at(step, problem, opt, gamma, lyap, gain, target)
    }

    /// The feasibility.md recipe, in two stages, with γ fixed at `target` (≥ γ*):
    /// 1. maximise λ_min of the Lyapunov variable V subject to V ⪯ 10·max(λ_max(V*), 1)·I
    ///    (V* from the min-γ solve). Uncapped, λ_min can only grow by inflating V in other
    ///    directions (measured on the aircraft: P eigenvalues 0.4–4.5 at the optimum became
    ///    2–2600 and ‖K‖ went from 4 to 140);
    /// 2. keep V ⪰ ½ t₁ I (t₁ from stage 1) and minimise the norm of the gain numerator
    ///    (X = KP or Y = QL), so that ‖K‖ ≤ ‖X‖ / λ_min(V) is as small as the bound allows.
    ///    Stage 1 alone left the motivating example's sequential K with a −1979 pole and
    ///    its sampled loop unstable at 10 kHz.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn regularised_at(
        &mut self,
        step: &str,
        problem: &Problem,
        opt: &Solution,
        gamma: crate::lmi::ScalarVar,
        lyap: MatVar,
        gain: MatVar,
        target: f64,
    ) -> Result<Solution, DesignError> {
        let g_opt = opt.scalar(gamma).map_err(self.model(step))?.max(1e-300);
        let slack = (target / g_opt - 1.0).max(1e-9);
        let v_star = opt.matrix(lyap).map_err(self.model(step))?;
        let cap0 = 10.0 * v_star.symmetric_eigenvalues().max().max(1.0);
        let k = lyap.rows();
        let strategy = self.strategy.name().to_string();
        let fail = |e: SolveError| DesignError::Solve {
            strategy: strategy.clone(),
            step: format!("{step} (regularised)"),
            cause: Box::new(e),
        };
        // A degenerate min-γ point can have V* with a condition number near 1e15 (the
        // helicopter's sequential step 2: λ(Q*) from 5.5e-7 to 1.2e9). The cap 10·λ_max(V*)
        // then leaves stage 1 too badly scaled for the solver, which stopped after one
        // iteration with a false dual-infeasibility certificate, and the design kept the
        // min-γ point (observer gains up to 1.7e12). The cap is a bound on how far V may
        // inflate, not part of the design, so stage 1 is retried with it 100× tighter, up
        // to CAP_RETRIES times (cvxpy on that problem: cap 1e8 solves, max |L| 6.1e3).
        const CAP_RETRIES: i32 = 3;
        let mut attempt = 0;
        let (capped, reg) = loop {
            let cap = cap0 / 100f64.powi(attempt);
            let mut capped = problem.clone();
            capped
                .add_positive_semidefinite(
                    "V ⪯ cap·I",
                    crate::lmi::FAMILY_REGULARISATION,
                    Expr::from(DMatrix::identity(k, k) * cap) - lyap.expr(),
                )
                .map_err(self.model(step))?;
            let why = match regularise(
                &capped,
                opt,
                gamma,
                slack,
                Regulariser::MaximiseMinEigenvalue(lyap),
                &self.settings,
            ) {
                Ok(r) if usable_stage(&r.solution) => {
                    if attempt > 0 {
                        self.notes.push(format!(
                            "{step}: regularisation stage 1 solved with the cap V ⪯ {cap:.3e}·I (10·λ_max(V*) = {cap0:.3e} failed)"
                        ));
                    }
                    break (capped, r);
                }
                Ok(r) => format!(
                    "regularisation stage 1 returned {:?} with a constraint violated (min slack {:.3e})",
                    r.solution.quality,
                    r.solution.min_slack()
                ),
                // The min-γ point itself is a design (the certificate judges it); the
                // regularisation only improves conditioning.
                Err(e @ SolveError::Model { .. }) => return Err(fail(e)),
                Err(e) => format!("regularisation failed ({e})"),
            };
            if attempt == CAP_RETRIES {
                self.notes.push(format!(
                    "{step}: {why} with the cap V ⪯ {cap:.3e}·I and {CAP_RETRIES} tighter ones; using the min-γ solution"
                ));
                return Ok(opt.clone());
            }
            attempt += 1;
        };
        self.record(
            &format!("{step} (regularised, stage 1)"),
            &reg.problem,
            &reg.solution,
        );
        let t1 = reg
            .solution
            .matrix(lyap)
            .map_err(self.model(step))?
            .symmetric_eigenvalues()
            .min();
        let mut floor = capped.clone();
        floor
            .add_positive_semidefinite(
                "V ⪰ ½t₁·I",
                crate::lmi::FAMILY_REGULARISATION,
                lyap.expr() - Expr::from(DMatrix::identity(k, k) * (0.5 * t1)),
            )
            .map_err(self.model(step))?;
        match regularise(
            &floor,
            opt,
            gamma,
            slack,
            Regulariser::MinimiseNorm(gain),
            &self.settings,
        ) {
            Ok(r2) if usable_stage(&r2.solution) => {
                self.record(
                    &format!("{step} (regularised, stage 2)"),
                    &r2.problem,
                    &r2.solution,
                );
                Ok(r2.solution)
            }
            Ok(r2) => {
                self.notes.push(format!(
                    "{step}: regularisation stage 2 returned {:?} with a constraint violated (min slack {:.3e}); using stage 1",
                    r2.solution.quality,
                    r2.solution.min_slack()
                ));
                Ok(reg.solution)
            }
            // Stage 2 only improves conditioning; stage 1 is already a valid design.
            Err(_) => Ok(reg.solution),
        }
    }

    pub(super) fn unsupported(&self, reason: String) -> DesignError {
        DesignError::Unsupported {
            strategy: self.strategy.name().into(),
            plant: self.plant.clone(),
            reason,
        }
    }

    /// Disturbance input of the controller design: D, or F/B when the plant has none.
    fn disturbance_input(&self) -> DMatrix<f64> {
        let dm = self.dm;
        if dm.l() > 0 {
            dm.D.clone()
        } else if dm.q() > 0 {
            dm.F.clone()
        } else {
            dm.B.clone()
        }
    }
}

/// Largest constraint violation, relative to the constraint's scale (at least 1), accepted
/// from an `AlmostSolved` regularisation stage (recomputed by nalgebra from the returned
/// variables, [`crate::lmi::ConstraintReport`]).
const STAGE_VIOLATION_TOLERANCE: f64 = 1e-6;

/// Whether a regularisation stage may replace the point it started from: `Solved`, or
/// `AlmostSolved` with every constraint met to [`STAGE_VIOLATION_TOLERANCE`] of its scale.
/// A stage only improves conditioning, so an inaccurate one is dropped rather than passed
/// on to the certificate (a random 8-state observer's stage 2 stopped at the iteration
/// limit as `AlmostSolved` with γ = 0.0118 fixed by an equality violated by 1.9e-3).
fn usable_stage(sol: &Solution) -> bool {
    sol.quality == crate::lmi::Quality::Solved
        || sol
            .constraints
            .iter()
            .all(|c| c.slack >= -STAGE_VIOLATION_TOLERANCE * c.scale.max(1.0))
}

pub(super) struct Controller {
    pub(super) K: DMatrix<f64>,
    P: DMatrix<f64>,
    pub(super) gamma_optimal: f64,
    pub(super) gamma: f64,
    Dw: DMatrix<f64>,
}

/// The robust state-feedback synthesis ((2.27), (3.43) and (4.20) are the same LMI) on the
/// design model with disturbance matrix `Dw`, solved for min γ: (problem, optimum, γ*).
fn min_gamma_state_feedback(
    ctx: &mut Ctx<'_>,
    step: &str,
    Dw: &DMatrix<f64>,
    Cx: &DMatrix<f64>,
) -> Result<(lmis::RobustStateFeedback, Solution, f64), DesignError> {
    let dm = ctx.dm;
    let rsf = lmis::robust_state_feedback(
        step,
        &dm.A,
        &dm.B,
        Dw,
        ctx.unc.as_ref(),
        Cx,
        ctx.opts.margin(),
    )
    .map_err(ctx.model(step))?;
    let opt = ctx.solve(step, &rsf.problem)?;
    let g_star = opt.scalar(rsf.gamma).map_err(ctx.model(step))?;
    Ok((rsf, opt, g_star))
}

/// (2.27): min γ, then regularised at γ = (1 + slack)γ* maximising λ_min(P).
pub(super) fn design_controller(
    ctx: &mut Ctx<'_>,
    step: &str,
    Dw: DMatrix<f64>,
    Cx: &DMatrix<f64>,
) -> Result<Controller, DesignError> {
    let (rsf, opt, gamma_optimal) = min_gamma_state_feedback(ctx, step, &Dw, Cx)?;
    let sol = ctx.regularised(step, &rsf.problem, &opt, rsf.gamma, rsf.P, rsf.X)?;
    Ok(Controller {
        K: rsf.gain(&sol).map_err(ctx.model(step))?,
        P: sol.matrix(rsf.P).map_err(ctx.model(step))?,
        gamma_optimal,
        gamma: sol.scalar(rsf.gamma).map_err(ctx.model(step))?,
        Dw,
    })
}

struct Observer {
    L: DMatrix<f64>,
    gamma_optimal: f64,
    gamma: f64,
}

/// (2.24): min γ, then regularised maximising λ_min(Q); with `region = (a, b)` the
/// observer poles are also confined to the strip a < Re λ < b (Lemma 1.3).
fn design_observer(
    ctx: &mut Ctx<'_>,
    step: &str,
    Abar: &DMatrix<f64>,
    Cbar: &DMatrix<f64>,
    Dbar: &DMatrix<f64>,
    Ce: &DMatrix<f64>,
    region: Option<(f64, f64)>,
) -> Result<Observer, DesignError> {
    let mut obs = lmis::observer_brl(step, Abar, Cbar, Dbar, Ce, ctx.opts.margin())
        .map_err(ctx.model(step))?;
    if let Some((a, b)) = region {
        lmis::add_pole_strip(
            &mut obs.problem,
            obs.Q,
            obs.Y,
            Abar,
            Cbar,
            a,
            b,
            ctx.opts.margin(),
        )
        .map_err(ctx.model(step))?;
    }
    let opt = ctx.solve(step, &obs.problem)?;
    let gamma_optimal = opt.scalar(obs.gamma).map_err(ctx.model(step))?;
    let sol = ctx.regularised(step, &obs.problem, &opt, obs.gamma, obs.Q, obs.Y)?;
    Ok(Observer {
        L: obs.gain(&sol).map_err(ctx.model(step))?,
        gamma_optimal,
        gamma: sol.scalar(obs.gamma).map_err(ctx.model(step))?,
    })
}

/// Sequential strategy at step-1 γ = `g`: the step-1 controller regularised at γ = g, then
/// step 2. `Ok(None)` when step 2 is infeasible there (Table 3.1's "Infeasible").
#[allow(clippy::type_complexity)]
fn sequential_at(
    ctx: &mut Ctx<'_>,
    rsf: &lmis::RobustStateFeedback,
    opt: &Solution,
    g: f64,
    aug: &Augmented,
    Cx: &DMatrix<f64>,
    Ce: &DMatrix<f64>,
) -> Result<Option<(DMatrix<f64>, DMatrix<f64>, Vec<f64>, f64)>, DesignError> {
    let step1 = format!("step 1 controller (3.43) at γ = {g:.6}");
    let sol = ctx.regularised_at(&step1, &rsf.problem, opt, rsf.gamma, rsf.P, rsf.X, g)?;
    let K = rsf.gain(&sol).map_err(ctx.model(&step1))?;
    let P = sol.matrix(rsf.P).map_err(ctx.model(&step1))?;
    let g_used = sol.scalar(rsf.gamma).map_err(ctx.model(&step1))?;
    let dm = ctx.dm;
    let step2 = format!("step 2 observer (3.44) at γ = {g:.6}");
    let s2 = lmis::sequential_step2(
        &dm.A,
        &dm.B,
        &dm.F,
        aug,
        ctx.unc.as_ref(),
        &K,
        &P,
        g_used,
        Cx,
        Ce,
        ctx.opts.margin(),
    )
    .map_err(ctx.model(&step2))?;
    ctx.export(&step2, &s2.problem);
    match s2.problem.solve(&ctx.settings) {
        Ok(sol2) => {
            ctx.record(&step2, &s2.problem, &sol2);
            // Λ leaves L free along high-gain directions: regularise like the γ designs,
            // with Σβ in the role of γ.
            let sol2 = ctx.regularised(&step2, &s2.problem, &sol2, s2.sum, s2.Q, s2.Y)?;
            let L = s2.gain(&sol2).map_err(ctx.model(&step2))?;
            let betas = s2
                .betas
                .iter()
                .map(|b| sol2.scalar(*b).unwrap_or(f64::NAN))
                .collect();
            // With Λ ≠ I, (3.44) does not imply a stable composite loop (digest A5): a
            // feasible step 2 whose loop is unstable is not a design, so the search goes on.
            let n = dm.n();
            let lm = LoopMatrices {
                N: &aug.Abar - &L * &aug.Cbar,
                G: aug.Bbar.clone(),
                L: L.clone(),
                H: DMatrix::zeros(aug.ne(), dm.p()),
                state_rows: aug.state_rows.clone(),
                fault_rows: aug.fault_rows.clone(),
                K: K.clone(),
                Kf: compensation_gain(dm).unwrap_or_else(|_| DMatrix::zeros(dm.m(), dm.q())),
            };
            let c = composite(dm, aug, &lm, &DMatrix::zeros(n, n), Cx, Ce);
            if certificate::max_real_eigenvalue(&c.A).map_or(true, |m| m >= 0.0) {
                return Ok(None);
            }
            Ok(Some((K, L, betas, g_used)))
        }
        // Near the feasibility boundary the solver may also stop without progress: for
        // the search this γ counts as not (reliably) feasible.
        Err(
            SolveError::Infeasible { .. }
            | SolveError::NumericalInaccuracy { .. }
            | SolveError::IterationLimit { .. },
        ) => Ok(None),
        Err(e) => Err(DesignError::Solve {
            strategy: ctx.strategy.name().into(),
            step: step2,
            cause: Box::new(e),
        }),
    }
}

pub(super) fn eigs(A: &DMatrix<f64>) -> Vec<[f64; 2]> {
    let mut v: Vec<[f64; 2]> = A
        .clone()
        .complex_eigenvalues()
        .iter()
        .map(|c| [c.re, c.im])
        .collect();
    v.sort_by(|a, b| a[0].partial_cmp(&b[0]).unwrap_or(std::cmp::Ordering::Equal));
    v
}

/// Deterministic unit-norm 𝓕 samples (r_M × r_N): ±I-like and seeded random.
fn uncertainty_samples(rm: usize, rn: usize) -> Vec<DMatrix<f64>> {
    let mut out = vec![DMatrix::identity(rm, rn), -DMatrix::identity(rm, rn)];
    let mut rng = crate::lmi::testbed::SeededRng::new(0xF7C0);
    for _ in 0..8 {
        let G = rng.normal_matrix(rm, rn);
        let s = G.clone().singular_values().max();
        out.push(G / s.max(1e-300));
    }
    out
}

pub(super) struct Claim {
    pub(super) name: String,
    pub(super) sys: StateSpace,
    pub(super) gamma: f64,
}

pub(super) fn certify_design(
    ctx: &Ctx<'_>,
    aug: &Augmented,
    lm: &LoopMatrices,
    Cx: &DMatrix<f64>,
    Ce: &DMatrix<f64>,
    claims: &[Claim],
) -> Result<CertificateReport, DesignError> {
    let dm = ctx.dm;
    let s = ctx.strategy.name().to_string();
    let hopts = HinfOptions::default();
    let cert_err = |what: &str| {
        let s = s.clone();
        let what = what.to_string();
        move |e| DesignError::Certificate {
            strategy: s.clone(),
            what: what.clone(),
            cause: e,
        }
    };
    let n = dm.n();
    let nominal = composite(dm, aug, lm, &DMatrix::zeros(n, n), Cx, Ce);
    let max_real =
        certificate::max_real_eigenvalue(&nominal.A).map_err(cert_err("composite loop"))?;
    if max_real >= 0.0 {
        return Err(DesignError::Unstable {
            strategy: s,
            max_real,
        });
    }
    let mut hinf = BTreeMap::new();
    let mut claimed = BTreeMap::new();
    let mut margin = BTreeMap::new();
    if nominal.B.ncols() > 0 && nominal.C.nrows() > 0 {
        let sys =
            StateSpace::strictly_proper(nominal.A.clone(), nominal.B.clone(), nominal.C.clone())
                .map_err(cert_err("composite loop"))?;
        let c = certificate::certify(&sys, None, &hopts).map_err(cert_err("composite loop"))?;
        if let (Some(u), Some(sw)) = (c.hinf_hamiltonian_upper, c.hinf_sweep) {
            hinf.insert("composite".to_string(), u.max(sw));
        }
    }
    for cl in claims
        .iter()
        .filter(|c| c.sys.B.ncols() > 0 && c.sys.C.nrows() > 0)
    {
        let c = certificate::check_bound(&cl.sys, cl.gamma, 1e-6, &hopts)
            .map_err(cert_err(&cl.name))?;
        let h = c
            .hinf_hamiltonian_upper
            .unwrap_or(f64::NAN)
            .max(c.hinf_sweep.unwrap_or(f64::NAN));
        hinf.insert(cl.name.clone(), h);
        claimed.insert(cl.name.clone(), cl.gamma);
        margin.insert(cl.name.clone(), cl.gamma - h);
    }
    let robust = ctx.unc.as_ref().map(|u| {
        let samples = uncertainty_samples(u.M.ncols(), u.N.nrows());
        let mut stable = 0;
        let mut worst = f64::NEG_INFINITY;
        for Fs in &samples {
            let dA = &u.M * Fs * &u.N;
            let c = composite(dm, aug, lm, &dA, Cx, Ce);
            let mr = certificate::max_real_eigenvalue(&c.A).unwrap_or(f64::INFINITY);
            worst = worst.max(mr);
            stable += (mr < 0.0) as usize;
        }
        RobustCheck {
            samples: samples.len(),
            stable,
            worst_max_real_eigenvalue: worst,
        }
    });
    let mut notes: Vec<String> = vec![
        "composite loop rebuilt from the gains in [x; e] coordinates (eq. 3.7), ΔA = 0: eigenvalues and H∞ norm d̄ → [C_x x; C_e e] by the Hamiltonian method".into(),
        "claimed bounds: each subsystem's H∞ norm (Hamiltonian bisection, checked against a frequency sweep) must not exceed its γ".into(),
    ];
    // Reported, not gated: the nominal and separated designs do not claim robustness, and
    // for the integrated ones the book's LMIs bound subsystems, not this composite loop
    // (docs/benchmarks.md: the motivating example's sequential and iterative loops).
    if let Some(rb) = robust.as_ref().filter(|rb| rb.stable < rb.samples) {
        let msg = format!(
            "robust samples: {} of {} composite loops with ΔA = M𝓕N, ‖𝓕‖ = 1, are unstable (worst max Re λ = {:.4e}): these gains do not hold the whole uncertainty set",
            rb.samples - rb.stable,
            rb.samples,
            rb.worst_max_real_eigenvalue
        );
        tracing::warn!("{msg}");
        notes.push(msg);
    }
    Ok(CertificateReport {
        hurwitz: true,
        max_real_eigenvalue: max_real,
        hinf,
        claimed,
        margin,
        robust,
        relation_residual: nominal.relation_residual,
        notes,
    })
}

pub(super) fn solve_records(solved: &[SolvedProblem]) -> Vec<SolveRecord> {
    solved
        .iter()
        .map(|s| SolveRecord {
            step: s.step.clone(),
            status: s.info.status.clone(),
            objective: s.objective,
            iterations: s.info.iterations,
            solve_time_s: s.info.solve_time_s,
            min_slack: f64::NAN,
        })
        .collect()
}

pub(super) fn generator() -> String {
    format!(
        "ftc-gateway design {} ({})",
        env!("CARGO_PKG_VERSION"),
        option_env!("FTC_GIT_COMMIT").unwrap_or("unknown commit")
    )
}

/// Design gains for `dm` (the design model of plant `plant`) with a strategy.
pub fn design(
    dm: &DesignModel,
    plant: &str,
    strategy: Strategy,
    opts: &DesignOptions,
) -> Result<Design, DesignError> {
    design_with(dm, plant, strategy, opts, None)
}

/// [`design`], writing every LMI problem as neutral JSON into `export_dir` (if given)
/// before it is solved.
pub fn design_with(
    dm: &DesignModel,
    plant: &str,
    strategy: Strategy,
    opts: &DesignOptions,
    export_dir: Option<&std::path::Path>,
) -> Result<Design, DesignError> {
    let t0 = Instant::now();
    opts.validate()?;
    let mut ctx = Ctx {
        notes: Vec::new(),
        export_dir: export_dir.map(|p| p.to_path_buf()),
        exported: 0,
        strategy,
        plant: plant.to_string(),
        dm,
        opts,
        settings: opts.settings(),
        unc: opts.uncertainty(dm)?,
        solved: Vec::new(),
    };
    if let Err(e) = dm.validate() {
        return Err(ctx.unsupported(format!("invalid design model: {e}")));
    }
    if strategy == Strategy::PitchFtc {
        return super::pitch::design(&mut ctx, t0);
    }
    if strategy == Strategy::AdaptiveDecoupling {
        let mut d = super::adaptive::design(&mut ctx)?;
        d.report.design_time_s = t0.elapsed().as_secs_f64();
        return Ok(d);
    }
    let n = dm.n();
    let Cx = opts.cx(n)?;
    let mut gamma = BTreeMap::new();
    let mut gamma_optimal = BTreeMap::new();
    let mut eigenvalues = BTreeMap::new();
    let mut notes = Vec::new();
    let mut iterations = Vec::new();
    let mut lambda = None;

    if dm.nonlinearity.is_some()
        && matches!(
            strategy,
            Strategy::Nominal | Strategy::Separated | Strategy::Simultaneous
        )
    {
        let mut d = super::chapter9::design(&mut ctx)?;
        d.report.design_time_s = t0.elapsed().as_secs_f64();
        return Ok(d);
    }
    if matches!(
        strategy,
        Strategy::Simultaneous | Strategy::SimultaneousState | Strategy::SimultaneousOutput
    ) {
        if dm.nonlinearity.is_some() {
            return Err(ctx.unsupported(
                "the chapter 5 designs are for linear models; use `simultaneous` (chapter 9) on a Lipschitz model".into(),
            ));
        }
        let fb = if strategy == Strategy::SimultaneousState {
            super::simultaneous::Feedback::State
        } else {
            super::simultaneous::Feedback::Output
        };
        let mut d = super::simultaneous::design(&mut ctx, fb)?;
        d.report.design_time_s = t0.elapsed().as_secs_f64();
        return Ok(d);
    }
    let needs_faults = strategy != Strategy::Nominal;
    if needs_faults && dm.q() == 0 {
        return Err(ctx.unsupported(
            "it estimates actuator faults, but the design model has none (q = 0)".into(),
        ));
    }
    let Kf = if needs_faults {
        compensation_gain(dm).map_err(|e| ctx.unsupported(e))?
    } else {
        DMatrix::zeros(dm.m(), dm.q())
    };

    let (aug, lm, claims, Ce) = match strategy {
        Strategy::Nominal | Strategy::Separated => {
            let dw = ctx.disturbance_input();
            let ctrl = design_controller(&mut ctx, "controller (2.27)", dw, &Cx)?;
            gamma.insert("controller".to_string(), ctrl.gamma);
            gamma_optimal.insert("controller".to_string(), ctrl.gamma_optimal);
            let (aug, N, G, L, state_rows, fault_rows, Ce, obs_sys) = if strategy
                == Strategy::Nominal
            {
                // Plain state observer: (2.24) with Ā = A, C̄ = C, D̄ = D (or F/B).
                let aug = Augmented::new(dm, 1);
                let Dd = ctx.disturbance_input();
                let Ce = opts.ce(n)?;
                // The plain state observer may decouple d with unbounded gain (γ* → 0 when
                // rank CD = rank D): confine its poles to be at most ten times faster than
                // the controller's (Lemma 1.3 strip) unless the options say otherwise.
                let fastest = (&dm.A + &dm.B * &ctrl.K)
                    .complex_eigenvalues()
                    .iter()
                    .map(|c| c.re.abs())
                    .fold(0.0, f64::max);
                let region = opts
                    .observer_region()
                    .or(Some((-10.0 * fastest.max(1.0), -1e-3)));
                let obs =
                    design_observer(&mut ctx, "observer (2.24)", &dm.A, &dm.C, &Dd, &Ce, region)?;
                gamma.insert("observer".to_string(), obs.gamma);
                gamma_optimal.insert("observer".to_string(), obs.gamma_optimal);
                let N = &dm.A - &obs.L * &dm.C;
                let sys = StateSpace::strictly_proper(N.clone(), Dd, Ce.clone()).map_err(|e| {
                    DesignError::Certificate {
                        strategy: strategy.name().into(),
                        what: "observer".into(),
                        cause: e,
                    }
                })?;
                let claim = Claim {
                    name: "observer".into(),
                    sys,
                    gamma: obs.gamma,
                };
                (
                    aug,
                    N,
                    dm.B.clone(),
                    obs.L,
                    (0..n).collect::<Vec<_>>(),
                    vec![],
                    Ce,
                    claim,
                )
            } else {
                let order = opts.augmentation_order.unwrap_or(1);
                let aug = Augmented::new(dm, order);
                let Ce = opts.ce(aug.ne())?;
                let obs = design_observer(
                    &mut ctx,
                    "observer (2.24)",
                    &aug.Abar,
                    &aug.Cbar,
                    &aug.Dbar,
                    &Ce,
                    opts.observer_region(),
                )?;
                gamma.insert("observer".to_string(), obs.gamma);
                gamma_optimal.insert("observer".to_string(), obs.gamma_optimal);
                let N = &aug.Abar - &obs.L * &aug.Cbar;
                let sys = StateSpace::strictly_proper(N.clone(), aug.Dbar.clone(), Ce.clone())
                    .map_err(|e| DesignError::Certificate {
                        strategy: strategy.name().into(),
                        what: "observer".into(),
                        cause: e,
                    })?;
                let claim = Claim {
                    name: "observer".into(),
                    sys,
                    gamma: obs.gamma,
                };
                let (sr, fr) = (aug.state_rows.clone(), aug.fault_rows.clone());
                let G = aug.Bbar.clone();
                (aug, N, G, obs.L, sr, fr, Ce, claim)
            };
            let nz = N.nrows();
            let lm = LoopMatrices {
                N,
                G,
                L,
                H: DMatrix::zeros(nz, dm.p()),
                state_rows,
                fault_rows,
                K: ctrl.K.clone(),
                Kf: Kf.clone(),
            };
            let ctrl_sys =
                StateSpace::strictly_proper(&dm.A + &dm.B * &ctrl.K, ctrl.Dw.clone(), Cx.clone())
                    .map_err(|e| DesignError::Certificate {
                    strategy: strategy.name().into(),
                    what: "controller".into(),
                    cause: e,
                })?;
            let claims = vec![
                Claim {
                    name: "controller".into(),
                    sys: ctrl_sys,
                    gamma: ctrl.gamma,
                },
                obs_sys,
            ];
            (aug, lm, claims, Ce)
        }
        Strategy::Sequential => {
            let order = opts.augmentation_order.unwrap_or(2);
            let aug = Augmented::new(dm, order);
            let Ce = opts.ce(aug.ne())?;
            let Dw = aug.Dtilde.clone();
            let step1 = "step 1 controller (3.43)";
            let (rsf, opt, g_star) = min_gamma_state_feedback(&mut ctx, step1, &Dw, &Cx)?;
            gamma_optimal.insert("controller".to_string(), g_star);
            let mut search: Vec<(f64, bool)> = Vec::new();
            let found = match opts.sequential_gamma {
                Some(g) => {
                    if g < g_star {
                        return Err(ctx.unsupported(format!(
                            "sequential_gamma = {g} is below the step-1 optimum γ* = {g_star:.6}"
                        )));
                    }
                    let r = sequential_at(&mut ctx, &rsf, &opt, g, &aug, &Cx, &Ce)?;
                    search.push((g, r.is_some()));
                    r.ok_or_else(|| {
                        ctx.unsupported(format!(
                            "step 2 (3.44) is infeasible at the given sequential_gamma = {g}"
                        ))
                    })?
                }
                None => {
                    // Table 3.1: the optimum γ* may leave step 2 infeasible; double γ until it
                    // is feasible, then bisect (geometrically) for the smallest feasible γ.
                    let mut g = ((1.0 + opts.slack()) * g_star).max(opts.gamma_floor());
                    let mut lo = None;
                    let mut hit = None;
                    for _ in 0..24 {
                        match sequential_at(&mut ctx, &rsf, &opt, g, &aug, &Cx, &Ce)? {
                            Some(r) => {
                                search.push((g, true));
                                hit = Some((g, r));
                                break;
                            }
                            None => {
                                search.push((g, false));
                                lo = Some(g);
                                g *= 2.0;
                            }
                        }
                    }
                    let (mut hi, mut best) = hit.ok_or_else(|| {
                        ctx.unsupported(format!(
                            "step 2 (3.44) stayed infeasible (or its composite loop unstable) up to γ = {:.4e} (γ* = {g_star:.4e})",
                            g / 2.0
                        ))
                    })?;
                    let had_lower = lo.is_some();
                    if let Some(mut lo) = lo {
                        for _ in 0..6 {
                            let mid = (lo * hi).sqrt();
                            match sequential_at(&mut ctx, &rsf, &opt, mid, &aug, &Cx, &Ce)? {
                                Some(r) => {
                                    search.push((mid, true));
                                    hi = mid;
                                    best = r;
                                }
                                None => {
                                    search.push((mid, false));
                                    lo = mid;
                                }
                            }
                        }
                    }
                    // At the threshold the step-2 solution is degenerate (Λ ~ 1e7, observer
                    // poles ~ −1e6 and ~ 0); like the book (γ = 40 against a threshold of
                    // 31) the design backs off by a factor above the smallest feasible γ.
                    let f = opts.sequential_gamma_factor();
                    if had_lower && f > 1.0 {
                        gamma_optimal.insert("controller_step2_threshold".to_string(), hi);
                        match sequential_at(&mut ctx, &rsf, &opt, f * hi, &aug, &Cx, &Ce)? {
                            Some(r) => {
                                search.push((f * hi, true));
                                best = r;
                            }
                            None => search.push((f * hi, false)),
                        }
                    }
                    best
                }
            };
            let (K, L, betas, g) = found;
            gamma.insert("controller".to_string(), g);
            lambda = Some(betas);
            if search.len() > 1 {
                notes.push(format!(
                    "step-1 γ searched for step-2 feasibility (Table 3.1): {}",
                    search
                        .iter()
                        .map(|(g, ok)| format!(
                            "{g:.4}{}",
                            if *ok { " feasible" } else { " infeasible" }
                        ))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            let N = &aug.Abar - &L * &aug.Cbar;
            let ne = aug.ne();
            let lm = LoopMatrices {
                N,
                G: aug.Bbar.clone(),
                L,
                H: DMatrix::zeros(ne, dm.p()),
                state_rows: aug.state_rows.clone(),
                fault_rows: aug.fault_rows.clone(),
                K: K.clone(),
                Kf: Kf.clone(),
            };
            let ctrl_sys = StateSpace::strictly_proper(&dm.A + &dm.B * &K, Dw, Cx.clone())
                .map_err(|e| DesignError::Certificate {
                    strategy: strategy.name().into(),
                    what: "controller".into(),
                    cause: e,
                })?;
            notes.push("step 2 minimises Σβ with Λ scaling the controller blocks (digest A5 reading); with Λ ≠ I the step-1 γ is not a bound on the composite loop, whose H∞ norm the certificate reports".into());
            (
                aug,
                lm,
                vec![Claim {
                    name: "controller".into(),
                    sys: ctrl_sys,
                    gamma: g,
                }],
                Ce,
            )
        }
        Strategy::Simultaneous
        | Strategy::PitchFtc
        | Strategy::AdaptiveDecoupling
        | Strategy::SimultaneousState
        | Strategy::SimultaneousOutput => unreachable!("dispatched above"),
        Strategy::RobustDecoupling => {
            let r = super::decoupling::design(&mut ctx, &Kf, &Cx)?;
            gamma.extend(r.gamma.clone());
            gamma_optimal.extend(r.gamma);
            iterations = r.iterations;
            notes.extend(r.notes);
            (r.aug, r.lm, r.claims, r.Ce)
        }
        Strategy::Iterative => {
            let aug = Augmented::new(dm, 2);
            let Ce = opts.ce(aug.ne())?;
            let Dw = aug.Dtilde.clone();
            // Baseline K₀ (Lemma 4.2). P1 of the first iteration may be infeasible at the
            // regularised optimum γ₀ (as step 2 of the sequential strategy is, Table 3.1):
            // double γ₀ until it is feasible (Remark 4.3: any robustly stabilising K₀ works).
            let step0 = "baseline K0 (4.20)";
            let (rsf, opt, g_star) = min_gamma_state_feedback(&mut ctx, step0, &Dw, &Cx)?;
            let mut g0 = ((1.0 + opts.slack()) * g_star).max(opts.gamma_floor());
            let unc0 = ctx.unc.clone();
            let no_gain = DMatrix::zeros(dm.m(), n);
            let base = IterationData {
                A: &dm.A,
                B: &dm.B,
                F: &dm.F,
                aug: &aug,
                unc: unc0.as_ref(),
                K_known: &no_gain,
                Cx: &Cx,
                Ce: &Ce,
                placement: opts.iterative.identity_placement,
                margin: opts.margin(),
                region: opts.observer_region(),
            };
            let mut baseline = None;
            // The baseline problem: (4.20) alone, or (4.20) with the P1 observer sub-block
            // imposed on P₀ once the regularised (4.20) baseline has left P1 infeasible.
            let mut joint: Option<(Problem, Solution)> = None;
            let step0_joint = "baseline K0 (4.20) + P1 observer sub-block";
            for _ in 0..24 {
                let (bp, bopt, bstep) = match &joint {
                    Some((p, o)) => (p, o, step0_joint),
                    None => (&rsf.problem, &opt, step0),
                };
                let sol = ctx.regularised_at(bstep, bp, bopt, rsf.gamma, rsf.P, rsf.X, g0)?;
                let K0 = rsf.gain(&sol).map_err(ctx.model(step0))?;
                let P0 = sol.matrix(rsf.P).map_err(ctx.model(step0))?;
                if let Some(first_p1) = p1_feasible(
                    &mut ctx,
                    &IterationData {
                        K_known: &K0,
                        ..base.clone()
                    },
                    &P0,
                    g0,
                )? {
                    baseline = Some((K0, P0, g0, first_p1));
                    break;
                }
                if joint.is_some() {
                    notes.push(format!("P1 of iteration 1 not feasible with the joint baseline at γ₀ = {g0:.6}; doubling γ₀"));
                    g0 *= 2.0;
                    continue;
                }
                // P1 is feasible iff its observer sub-block {e, M̄, C_e, P_b} is (see
                // lmis::iterative_observer_level), and that block is linear in P: the
                // smallest γ₀ at which some baseline of (4.20) (any robustly stabilising K₀
                // will do, Remark 4.3) keeps P1 feasible is one LMI problem.
                let level = observer_level(&mut ctx, &base, &P0, g0);
                let jp =
                    lmis::iterative_joint_baseline(&base, &rsf, 1.0).map_err(ctx.model(step0))?;
                let jstep = step0_joint.to_string();
                ctx.export(&jstep, &jp);
                match jp.solve(&ctx.settings) {
                    Ok(js) => {
                        ctx.record(&jstep, &jp, &js);
                        let gj = js.scalar(rsf.gamma).map_err(ctx.model(&jstep))?;
                        let f = opts.sequential_gamma_factor();
                        notes.push(format!(
                            "P1 of iteration 1 infeasible with the regularised baseline at γ₀ = {g0:.6} (observer sub-block level μ = {level}, needs < 1); (4.20) with the P1 observer sub-block imposed on P₀ has min γ₀ = {gj:.6}; baseline regularised at {f} × that"
                        ));
                        gamma_optimal.insert("baseline_p1_threshold".to_string(), gj);
                        g0 = g0.max(f * gj);
                        joint = Some((jp, js));
                    }
                    Err(
                        e @ (SolveError::Infeasible { .. }
                        | SolveError::NumericalInaccuracy { .. }
                        | SolveError::IterationLimit { .. }),
                    ) => {
                        let strip = if opts.observer_region().is_some() {
                            " (within observer_region)"
                        } else {
                            ""
                        };
                        let joint_verdict = if matches!(e, SolveError::Infeasible { .. }) {
                            format!("has no solution at any γ₀ ({e})")
                        } else {
                            format!("was not solved ({e})")
                        };
                        return Err(ctx.unsupported(format!(
                            "P1 (4.31) stayed infeasible: P1 is feasible iff its observer sub-block {{e, M̄, C_e, P_b}} is, i.e. iff some ASUIO{strip} has ‖[γ₀^(-1/2) C_e; P₀^(-1/2) [I 0]] (sI − N_o)⁻¹ ΘM̄‖∞ < 1; with the regularised baseline at γ₀ = {g0:.4e} the smallest such norm is {level}, and (4.20) with the sub-block imposed on P₀ {joint_verdict}"
                        )));
                    }
                    Err(e) => {
                        return Err(DesignError::Solve {
                            strategy: strategy.name().into(),
                            step: jstep,
                            cause: Box::new(e),
                        })
                    }
                }
            }
            let (K0, P0, g0, first_p1) = baseline.ok_or_else(|| {
                ctx.unsupported(format!(
                    "P1 (4.31) stayed infeasible up to γ₀ = {:.4e} with a baseline of (4.20) satisfying the P1 observer sub-block",
                    g0 / 2.0
                ))
            })?;
            let mut first_p1 = Some(first_p1);
            let ctrl = Controller {
                K: K0,
                P: P0,
                gamma_optimal: g_star,
                gamma: g0,
                Dw,
            };
            gamma.insert("baseline".to_string(), ctrl.gamma);
            gamma_optimal.insert("baseline".to_string(), ctrl.gamma_optimal);
            let mut K_known = ctrl.K.clone();
            let mut P = ctrl.P.clone();
            let mut g_prev = ctrl.gamma;
            let io = &opts.iterative;
            let mut last = None;
            // The last P1 with the data it was solved at (K_known, P, γ), for the observer
            // regularisation after the loop.
            let mut last_p1 = None;
            let unc = ctx.unc.clone();
            for j in 1..=io.max_iterations {
                let d = IterationData {
                    A: &dm.A,
                    B: &dm.B,
                    F: &dm.F,
                    aug: &aug,
                    unc: unc.as_ref(),
                    K_known: &K_known,
                    Cx: &Cx,
                    Ce: &Ce,
                    placement: io.identity_placement,
                    margin: opts.margin(),
                    region: opts.observer_region(),
                };
                let s1 = format!("P1 j={j}");
                // P1 of the first iteration was solved with the baseline (K₀, P₀, γ₀) when
                // checking its feasibility: the same problem, not solved twice.
                let (p1, sol1) = match first_p1.take() {
                    Some((p1, sol1)) => {
                        ctx.record(&s1, &p1.problem, &sol1);
                        (p1, sol1)
                    }
                    None => {
                        let p1 = lmis::iterative_observer_step(&d, &P, g_prev)
                            .map_err(ctx.model(&s1))?;
                        let sol1 = ctx.solve(&s1, &p1.problem)?;
                        (p1, sol1)
                    }
                };
                last_p1 = Some((j, p1.clone(), sol1.clone(), K_known.clone(), g_prev));
                let Q = sol1.matrix(p1.Q).map_err(ctx.model(&s1))?;
                let X = sol1.matrix(p1.X).map_err(ctx.model(&s1))?;
                let Y = sol1.matrix(p1.Y).map_err(ctx.model(&s1))?;
                let b: Vec<f64> = p1
                    .betas
                    .iter()
                    .map(|v| sol1.scalar(*v).unwrap_or(f64::NAN))
                    .collect();
                let s2 = format!("P2 j={j}");
                let p2 =
                    lmis::iterative_controller_step(&d, &Q, &X, &Y, [b[0], b[1], b[2], b[3], b[4]])
                        .map_err(ctx.model(&s2))?;
                // At the γ floor, the smallest γ any design here is fixed at (a min-γ
                // optimum of ~0: γ → 0 buys nothing but unbounded gains), P2 could only
                // chase γ below it; the helicopter's did for 36 and 181 interior-point
                // iterations and returned a larger γ both times. It is not solved there.
                let accepted = if at_gamma_floor(g_prev, opts.gamma_floor()) {
                    notes.push(format!("γ⁽ʲ⁻¹⁾ = {g_prev:.6} is at the γ floor: P2 of iteration {j} not solved, the iteration stops (Prop. 2 keeps K_known)"));
                    None
                } else {
                    ctx.export(&s2, &p2.problem);
                    solve_p2(
                        &mut ctx,
                        &mut notes,
                        &p2,
                        &s2,
                        &format!("P2 of iteration {j}"),
                        "kept the previous iterate (Prop. 2)",
                        g_prev,
                    )?
                };
                let Some((g, Pj, Mj)) = accepted else {
                    iterations.push(IterationRecord {
                        j,
                        gamma: g_prev,
                        betas: b,
                        change: 0.0,
                    });
                    last = Some((Q, X, Y));
                    break;
                };
                let Kj = Mj
                    * Pj.clone()
                        .try_inverse()
                        .ok_or_else(|| ctx.model(&s2)(LmiError::Invalid("P singular".into())))?;
                K_known += Kj;
                P = Pj;
                let change = (g - g_prev).abs();
                iterations.push(IterationRecord {
                    j,
                    gamma: g,
                    betas: b,
                    change,
                });
                g_prev = g;
                last = Some((Q, X, Y));
                if change < io.epsilon {
                    break;
                }
            }
            if iterations.last().is_some_and(|r| r.change >= io.epsilon) {
                notes.push(format!(
                    "stopped at the iteration cap ({}) before |Δγ| < ε = {}",
                    io.max_iterations, io.epsilon
                ));
            }
            gamma_optimal.insert("iterative".to_string(), g_prev);
            // The observer gains come from the last P1 only. When its min-Σβ point has a
            // near-singular Q (the optimum on the boundary of Q ≻ 0, where H = Q⁻¹X and
            // L₁ = Q⁻¹Y blow up), regularise it and redo its P2 with the regularised point.
            // Algorithm 4.1 itself runs on the min-Σβ points: regularising every P1 stalled
            // the aircraft at γ = 5.759 after 6 iterations (2.627 without) and left its FE
            // RMSE on aircraft-ch3 at 0.078 (sequential 0.039); regularising only the last,
            // well-conditioned aircraft P1 (λ_min/λ_max(Q*) = 1.1e-3) slowed its observer
            // and gave 0.072. The motivating example's last P1 has λ_min/λ_max = 5e-11.
            let (jl, p1l, opt1l, Kl, gl) = last_p1.expect("at least one iteration");
            let sl = format!("P1 j={jl}");
            let q_eig = opt1l
                .matrix(p1l.Q)
                .map_err(ctx.model(&sl))?
                .symmetric_eigenvalues();
            let q_ratio = q_eig.min() / q_eig.max();
            let reg = if q_ratio < P1_NEAR_SINGULAR {
                notes.push(format!("P1 of iteration {jl}: λ_min/λ_max(Q) = {q_ratio:.3e} < {P1_NEAR_SINGULAR:e} at the min-Σβ point (unbounded observer gains); regularised"));
                regularised_p1(&mut ctx, &sl, &p1l, &opt1l)?
            } else {
                None
            };
            if let Some(reg) = reg {
                let d = IterationData {
                    A: &dm.A,
                    B: &dm.B,
                    F: &dm.F,
                    aug: &aug,
                    unc: unc.as_ref(),
                    K_known: &Kl,
                    Cx: &Cx,
                    Ce: &Ce,
                    placement: io.identity_placement,
                    margin: opts.margin(),
                    region: opts.observer_region(),
                };
                let (Kr, gr, qxy) =
                    controller_after_regularised_p1(&mut ctx, &mut notes, &d, &p1l, &reg, gl, jl)?;
                K_known = Kr;
                g_prev = gr;
                last = Some(qxy);
            }
            gamma.insert("iterative".to_string(), g_prev);
            let (Q, X, Y) = last.expect("at least one iteration");
            let Qlu = Q.lu();
            let H = Qlu
                .solve(&X)
                .ok_or_else(|| ctx.model("recovery")(LmiError::Invalid("Q singular".into())))?;
            let L1 = Qlu
                .solve(&Y)
                .ok_or_else(|| ctx.model("recovery")(LmiError::Invalid("Q singular".into())))?;
            let ne = aug.ne();
            let Theta = DMatrix::identity(ne, ne) - &H * &aug.Cbar;
            let N = &Theta * &aug.Abar - &L1 * &aug.Cbar;
            let G = &Theta * &aug.Bbar;
            let L = &L1 + &N * &H;
            let lm = LoopMatrices {
                N,
                G,
                L,
                H,
                state_rows: aug.state_rows.clone(),
                fault_rows: aug.fault_rows.clone(),
                K: K_known.clone(),
                Kf: Kf.clone(),
            };
            let base_sys =
                StateSpace::strictly_proper(&dm.A + &dm.B * &ctrl.K, ctrl.Dw.clone(), Cx.clone())
                    .map_err(|e| DesignError::Certificate {
                    strategy: strategy.name().into(),
                    what: "baseline".into(),
                    cause: e,
                })?;
            notes.push("ASUIO gains from H = Q⁻¹X, L₁ = Q⁻¹Y: N = ΘĀ − L₁C̄, G = ΘB̄, L = L₁ + NH (Remark 4.2)".into());
            (
                aug,
                lm,
                vec![Claim {
                    name: "baseline".into(),
                    sys: base_sys,
                    gamma: ctrl.gamma,
                }],
                Ce,
            )
        }
    };

    let certificate = certify_design(&ctx, &aug, &lm, &Cx, &Ce, &claims)?;
    eigenvalues.insert("controller".to_string(), eigs(&(&dm.A + &dm.B * &lm.K)));
    eigenvalues.insert("observer".to_string(), eigs(&lm.N));
    let comp = composite(dm, &aug, &lm, &DMatrix::zeros(n, n), &Cx, &Ce);
    eigenvalues.insert("composite".to_string(), eigs(&comp.A));

    notes.append(&mut ctx.notes);
    let solves = solve_records(&ctx.solved);
    let statuses = ctx
        .solved
        .iter()
        .map(|s| format!("{}: {}", s.step, s.info.status))
        .collect();
    let record = CertificateRecord {
        hurwitz: certificate.hurwitz,
        max_real_eigenvalue: certificate.max_real_eigenvalue,
        hinf: certificate.hinf.clone(),
        claimed: certificate.claimed.clone(),
        notes: certificate.notes.clone(),
    };
    let gains = Gains {
        provenance: Provenance {
            plant: plant.to_string(),
            plant_fingerprint: dm.fingerprint(),
            options_fingerprint: opts.fingerprint(),
            strategy: strategy.name().into(),
            solver: "clarabel 0.11 (PSD triangle cones, qdldl)".into(),
            solver_status: statuses,
            gamma: gamma.clone(),
            certificate: record,
            generator: generator(),
        },
        observer: ObserverGains {
            kind: match strategy {
                Strategy::Nominal => "luenberger",
                Strategy::Separated | Strategy::Sequential => "augmented-luenberger",
                Strategy::Iterative => "asuio",
                Strategy::Simultaneous
                | Strategy::PitchFtc
                | Strategy::AdaptiveDecoupling
                | Strategy::SimultaneousState
                | Strategy::SimultaneousOutput => "asuio",
                Strategy::RobustDecoupling => "augmented-luenberger",
            }
            .into(),
            N: Rows::from_matrix(&lm.N),
            G: Rows::from_matrix(&lm.G),
            L: Rows::from_matrix(&lm.L),
            H: Rows::from_matrix(&lm.H),
            state_rows: lm.state_rows.clone(),
            fault_rows: lm.fault_rows.clone(),
            sensor_fault_rows: vec![],
            Ng: None,
        },
        controller: ControllerGains {
            K: Rows::from_matrix(&lm.K),
            Kf: Rows::from_matrix(&lm.Kf),
            sliding: None,
        },
        loop_settings: Default::default(),
        pitch: None,
        smc: None,
        adaptive: None,
    };
    let report = DesignReport {
        strategy: strategy.name().into(),
        plant: plant.into(),
        status: "certified".into(),
        gamma,
        gamma_optimal,
        certificate,
        solves,
        iterations,
        lambda,
        eigenvalues,
        design_time_s: t0.elapsed().as_secs_f64(),
        notes,
    };
    Ok(Design {
        gains,
        report,
        problems: ctx.solved,
    })
}
