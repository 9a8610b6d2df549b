//! Chapter 5 — simultaneous integration of FE and FTC for linear plants: the augmented
//! model with actuator and sensor faults (5.2), the reduced-order ASUIO of Sect. 5.3.1 with
//! the state-feedback sliding-mode FTC (Theorem 5.2) and the full-order ASUIO of Sect. 5.4.1
//! with the output-feedback sliding-mode FTC (Theorem 5.3), each as one LMI problem with the
//! equality `P B = B P̂` relaxed as (5.49)–(5.51) / (5.80)–(5.82) do.
//!
//! Pure computation. Readings of the digest (`../shared/book/ch05.md`) and where we depart:
//! - **(5.51) lists the equality it relaxes.** We impose the relaxation (5.50)
//!   `[βI, PB − BP̂; ★, βI] ⪰ 0` instead of the equality and minimise `α γ̄ + β`; the
//!   certificate then judges the recovered gains on the real closed loop, so a β that is
//!   not ≈ 0 cannot pass unnoticed.
//! - **Sign of the reduced-order error.** (5.4) defines `e_s = ẑ − z` (estimate − true),
//!   so the equivalent closed loop is `ẋ = (Γ₁A − BK_s)x − F₁e_s + …`, while (5.37)/(5.40)
//!   print `+F₁e_s` with `ė_s = … + W₁D̄d̄` — a sign mix that is not a congruence of the
//!   consistent system (the digest's "it does not matter" flips both couplings together).
//!   We build (5.40) with χ₁₂ = −PF₁ (the derivation). On Example 1 both signs give the
//!   same optimum, γ_s = 0.50503 (measured with cvxpy + CLARABEL).
//! - **Uncertainty factorisation of the DC motor.** The optimum γ_s ≈ 0.505 and
//!   γ_o ≈ 0.5808 of the book reproduce only with `M₀ = [0 1; 1 0]`, `N₀ = 0.01·I`
//!   (α in N₀); the digest's `M₀ = α[0 1; 1 0]`, `N₀ = I` gives 0.7807 and 0.8280, because
//!   (5.40) carries `2N₀ᵀN₀` and `PΓ₁M₀` against unit blocks, so the split is not
//!   immaterial. The plants crate carries the reproducing factorisation.
//! - **Output perturbations** (`D₂ ≠ 0`, chapter 7's plants) are treated as additional
//!   sensor faults (`F_s ← [F_s D₂]`), as chapter 7 does for its "simultaneous" comparator.
//! - **Equivalent control in the law.** (5.27)/(5.61) are u = u_l + u_n with
//!   u_l = −Kx − Ef̂_a, and (5.31)/(5.65) assume the unit-vector term u_n supplies the
//!   "equivalent" −N(A x + D d) so that the loop is (5.32)/(5.66), ẋ = (ΓA − BK)x + …
//!   A bounded ϱ·s/‖s‖ cannot supply the unbounded −NAx (measured on the open-loop
//!   unstable LoE example: with ε = 0.0115 and σ = 1 the loop diverged before η̂ caught
//!   up). The known part is therefore in the linear law: u_l = −(K + NA)x̂ − Ef̂_a
//!   (NA → N₂CA for output feedback), so with ϱ → 0 the loop *is* the certified
//!   (5.32)/(5.66), and u_n is left the bounded remainder (d, ΔAx, estimation error).
//!   The gains file stores that K. [`sliding_motion`] explains the second departure
//!   (a Hurwitz sliding motion is required, so the default Y is 0).
//! - **Necessary conditions before the solve.** On ker Bᵀ the −BR₁ / −BX₁ terms of
//!   (5.40)/(5.70) vanish, so their [x | w₁ | z_x] block restricted there must be
//!   negative definite on its own (a bounded-real norm < 1; an LMI in P_o for (5.70) when
//!   that norm is ≥ 1). A plant that fails it is refused by name ([`theorem_5_2_necessary_norm`],
//!   [`theorem_5_3_necessary_t`]): Clarabel ends such problems in NumericalError or
//!   AlmostPrimalInfeasible, not with a certificate (measured on random 8/16-state plants
//!   and the aircraft, docs/bench-strategies.md).
//! - **State feedback needs the state.** Theorem 5.2 feeds back x; the loop uses
//!   `x̂ = C†(y − F_s f̂_s)` (the corrected measurement y_c of (5.37)), so C must have full
//!   column rank.
//!
//! Gains (Sect. 5.3.1, 5.4.1): reduced order `M = M₁ − ZM₂`, `H = H₁ + ZH₂`,
//! `[T₁ H] = ΨΦ† + Z(I − ΦΦ†)`, `R = T₁ + MH`, `G = (L − HC̄)B̄`; full order
//! `M_o = ΘĀ − L₁C̄`, `G_o = ΘB̄`, `L_o = L₁ + M_oH_o`, Θ = I − H_oC̄. Sliding functions
//! (5.25)/(5.59): `N₁ = B† − Y₁(I − BB†)`, `N₂ = (CB)† − Y₂(I − CB(CB)†)`.
#![allow(non_snake_case)]

use super::augment::pinv;
use super::checks::{self, fmt_complex, Zeros};
use super::lmis::Uncertainty;
use crate::lmi::{he, BlockMatrix, Expr, LmiError, MatVar, Problem, ScalarVar, Solution};
use nalgebra::DMatrix;
use plants::design::DesignModel;

/// Family labels (infeasibility reports name them).
pub mod family {
    /// (5.40).
    pub const THEOREM_5_2: &str = "simultaneous LMI (5.40), Theorem 5.2";
    /// (5.70).
    pub const THEOREM_5_3: &str = "simultaneous LMI (5.70), Theorem 5.3";
    /// (5.50) / (5.81).
    pub const RELAXATION: &str = "equality relaxation (5.50)/(5.81) of PB = BP̂";
    /// P, Q ≻ 0.
    pub const POSITIVITY: &str = "Lyapunov matrix ≻ 0";
}

/// The chapter 5 model (5.1) and its augmentation (5.2): x̄ = [x; f_a; f_s].
#[derive(Clone, Debug)]
pub struct Chapter5Model {
    /// n × n.
    pub A: DMatrix<f64>,
    /// n × m.
    pub B: DMatrix<f64>,
    /// p × n.
    pub C: DMatrix<f64>,
    /// n × l.
    pub D: DMatrix<f64>,
    /// n × q (actuator faults; F_m for multiplicative faults, Sect. 5.5).
    pub Fa: DMatrix<f64>,
    /// p × q₁ (sensor faults, plus output perturbations read as sensor faults).
    pub Fs: DMatrix<f64>,
    /// ΔA = M₀ F₀ N₀.
    pub unc: Option<Uncertainty>,
    /// Ā.
    pub Abar: DMatrix<f64>,
    /// B̄.
    pub Bbar: DMatrix<f64>,
    /// C̄ = [C 0 F_s].
    pub Cbar: DMatrix<f64>,
    /// D̄ = diag(D, I_q, I_q₁) arranged as (5.2).
    pub Dbar: DMatrix<f64>,
    /// M̄₀ = [M₀; 0].
    pub Mbar: Option<DMatrix<f64>>,
    /// How many trailing columns of F_s are output perturbations (D₂).
    pub pseudo_sensor_faults: usize,
}

impl Chapter5Model {
    /// From a design model and its uncertainty.
    pub fn new(dm: &DesignModel, unc: Option<Uncertainty>) -> Chapter5Model {
        let (n, m, p) = (dm.n(), dm.m(), dm.p());
        let d2_cols: Vec<usize> = (0..dm.D2.ncols())
            .filter(|&j| dm.D2.column(j).amax() > 0.0)
            .collect();
        let q1 = dm.q1() + d2_cols.len();
        let mut Fs = DMatrix::zeros(p, q1);
        Fs.view_mut((0, 0), (p, dm.q1())).copy_from(&dm.Fs);
        for (k, &j) in d2_cols.iter().enumerate() {
            Fs.column_mut(dm.q1() + k).copy_from(&dm.D2.column(j));
        }
        let q = dm.q();
        let l = dm.l();
        let nb = n + q + q1;
        let mut Abar = DMatrix::zeros(nb, nb);
        Abar.view_mut((0, 0), (n, n)).copy_from(&dm.A);
        Abar.view_mut((0, n), (n, q)).copy_from(&dm.F);
        let mut Bbar = DMatrix::zeros(nb, m);
        Bbar.view_mut((0, 0), (n, m)).copy_from(&dm.B);
        let mut Cbar = DMatrix::zeros(p, nb);
        Cbar.view_mut((0, 0), (p, n)).copy_from(&dm.C);
        Cbar.view_mut((0, n + q), (p, q1)).copy_from(&Fs);
        let mut Dbar = DMatrix::zeros(nb, l + q + q1);
        Dbar.view_mut((0, 0), (n, l)).copy_from(&dm.D);
        Dbar.view_mut((n, l), (q + q1, q + q1)).fill_with_identity();
        let Mbar = unc.as_ref().map(|u| {
            let mut Mb = DMatrix::zeros(nb, u.M.ncols());
            Mb.view_mut((0, 0), (n, u.M.ncols())).copy_from(&u.M);
            Mb
        });
        Chapter5Model {
            A: dm.A.clone(),
            B: dm.B.clone(),
            C: dm.C.clone(),
            D: dm.D.clone(),
            Fa: dm.F.clone(),
            Fs,
            unc,
            Abar,
            Bbar,
            Cbar,
            Dbar,
            Mbar,
            pseudo_sensor_faults: d2_cols.len(),
        }
    }

    /// n.
    pub fn n(&self) -> usize {
        self.A.nrows()
    }
    /// m.
    pub fn m(&self) -> usize {
        self.B.ncols()
    }
    /// p.
    pub fn p(&self) -> usize {
        self.C.nrows()
    }
    /// q.
    pub fn q(&self) -> usize {
        self.Fa.ncols()
    }
    /// q₁.
    pub fn q1(&self) -> usize {
        self.Fs.ncols()
    }
    /// l.
    pub fn l(&self) -> usize {
        self.D.ncols()
    }
    /// n + q + q₁.
    pub fn nb(&self) -> usize {
        self.Abar.nrows()
    }

    /// Assumptions 5.1, 5.2 (and 5.5 for output feedback), each failing with the condition
    /// named; on success, notes of what was verified.
    pub fn check_assumptions(&self, output_feedback: bool) -> Result<Vec<String>, String> {
        let (n, m, p, q, q1) = (self.n(), self.m(), self.p(), self.q(), self.q1());
        let mut notes = Vec::new();
        if q + q1 == 0 {
            return Err(
                "the model has neither actuator nor sensor faults to estimate (q = q₁ = 0)".into(),
            );
        }
        if let Err(e) = checks::controllable(&self.A, &self.B) {
            return Err(format!(
                "Assumption 5.1 fails: (A, B) is not controllable (uncontrollable eigenvalues {})",
                fmt_complex(&e)
            ));
        }
        let rb = checks::rank(&self.B);
        if rb != m {
            return Err(format!(
                "Assumption 5.1 fails: B must have full column rank m = {m}, but rank B = {rb}"
            ));
        }
        let rbf = checks::rank(&checks::hstack(&[&self.B, &self.Fa]));
        if rbf != rb {
            return Err(format!(
                "Assumption 5.1 fails: the actuator fault is not matched, rank[B F_a] = {rbf} ≠ rank B = {rb} \
                 (Sect. 5.5: split F_a into B B†F_a and treat the rest as a disturbance)"
            ));
        }
        let (rfa, rfs) = (checks::rank(&self.Fa), checks::rank(&self.Fs));
        if rfa != q || rfs != q1 {
            return Err(format!(
                "Assumption 5.2 fails: rank F_a = {rfa} (needs q = {q}) and rank F_s = {rfs} (needs q₁ = {q1})"
            ));
        }
        if q + q1 > p {
            return Err(format!(
                "Assumption 5.2 fails: q + q₁ = {} faults cannot be reconstructed from p = {p} outputs",
                q + q1
            ));
        }
        let mut Ft = DMatrix::zeros(n, q + q1);
        Ft.view_mut((0, 0), (n, q)).copy_from(&self.Fa);
        let mut Dt = DMatrix::zeros(p, q + q1);
        Dt.view_mut((0, q), (p, q1)).copy_from(&self.Fs);
        match checks::invariant_zeros(&self.A, &Ft, &self.C, &Dt) {
            Zeros::Degenerate {
                normal_rank,
                needed,
            } => {
                return Err(format!(
                    "Assumption 5.2 fails: the Rosenbrock matrix of (A, [F_a 0], C, [0 F_s]) has normal rank \
                     {normal_rank} < {needed}, so the faults are not separable from the outputs"
                ))
            }
            Zeros::Finite(z) => {
                let bad: Vec<_> = z.iter().copied().filter(|c| c.re >= -1e-9).collect();
                if !bad.is_empty() {
                    return Err(format!(
                        "Assumption 5.2 fails: (A, [F_a 0], C, [0 F_s]) has invariant zeros in the closed \
                         right half-plane: {}",
                        fmt_complex(&bad)
                    ));
                }
                notes.push(format!(
                    "Assumption 5.2: invariant zeros of (A, [F_a 0], C, [0 F_s]) = {{{}}}",
                    fmt_complex(&z)
                ));
            }
        }
        if output_feedback {
            let rcb = checks::rank(&(&self.C * &self.B));
            if rcb != rb {
                return Err(format!(
                    "Assumption 5.5 fails: rank CB = {rcb} ≠ rank B = {rb}, so N₂CB = I cannot hold"
                ));
            }
            if let Err(e) = checks::detectable(&self.Abar, &self.Cbar) {
                return Err(format!(
                    "the augmented pair (Ā, C̄) of (5.2) is not detectable (modes {}), so no full-order ASUIO exists",
                    fmt_complex(&e)
                ));
            }
        } else {
            let rc = checks::rank(&self.C);
            if rc != n {
                return Err(format!(
                    "Theorem 5.2 feeds back the state: C must have full column rank n = {n} to read x from \
                     y − F_s f̂_s, but rank C = {rc} (use feedback = \"output\", Theorem 5.3)"
                ));
            }
        }
        notes.push("Assumptions 5.1–5.2 hold (controllable, B full column rank, matched F_a, no RHP invariant zeros)".into());
        Ok(notes)
    }
}

/// `X† − Y(I − XX†)` — the switching matrix of (5.25) (X = B) and (5.59) (X = CB).
pub fn switching_matrix(X: &DMatrix<f64>, Y: &DMatrix<f64>) -> DMatrix<f64> {
    let Xp = pinv(X);
    let k = X.nrows();
    &Xp - Y * (DMatrix::identity(k, k) - X * &Xp)
}

/// The parametrisation (5.9)–(5.23) of the reduced-order ASUIO.
#[derive(Clone, Debug)]
pub struct ReducedOrder {
    /// L = [0 I_{q+q₁}].
    pub Lsel: DMatrix<f64>,
    /// Φ = [C̄S₂; C̄ĀS₂].
    pub Phi: DMatrix<f64>,
    /// Ψ = LĀS₂.
    pub Psi: DMatrix<f64>,
    /// Ω = [C̄S₁; C̄ĀS₁].
    pub Omega: DMatrix<f64>,
    /// M₁ = LĀS₁ − ΨΦ†Ω.
    pub M1: DMatrix<f64>,
    /// M₂ = (I − ΦΦ†)Ω.
    pub M2: DMatrix<f64>,
    /// H₁ = ΨΦ†Π.
    pub H1: DMatrix<f64>,
    /// H₂ = (I − ΦΦ†)Π.
    pub H2: DMatrix<f64>,
    /// H̄₁ = H₁C̄ − L.
    pub Hbar1: DMatrix<f64>,
    /// ΨΦ†.
    pub PsiPhiPinv: DMatrix<f64>,
    /// I − ΦΦ†.
    pub Proj: DMatrix<f64>,
}

/// The reduced-order observer ξ̇ = Mξ + Gu + Ry, ẑ = ξ + Hy.
#[derive(Clone, Debug)]
pub struct ReducedGains {
    /// M.
    pub M: DMatrix<f64>,
    /// G.
    pub G: DMatrix<f64>,
    /// R.
    pub R: DMatrix<f64>,
    /// H.
    pub H: DMatrix<f64>,
    /// T = L − HC̄.
    pub T: DMatrix<f64>,
    /// W₁ = H̄₁ + ZH₂C̄ (= −T).
    pub W1: DMatrix<f64>,
}

impl ReducedOrder {
    /// Builds the parametrisation; errors name the failing rank condition.
    pub fn new(model: &Chapter5Model) -> Result<ReducedOrder, String> {
        let (n, p, nb) = (model.n(), model.p(), model.nb());
        let ne = nb - n;
        let mut Lsel = DMatrix::zeros(ne, nb);
        Lsel.view_mut((0, n), (ne, ne)).fill_with_identity();
        let S1 = Lsel.transpose();
        let S2 = DMatrix::identity(nb, nb) - &S1 * &Lsel;
        let (Ab, Cb) = (&model.Abar, &model.Cbar);
        let Phi = checks::vstack(&[&(Cb * &S2), &(Cb * Ab * &S2)]);
        let Psi = &Lsel * Ab * &S2;
        let Omega = checks::vstack(&[&(Cb * &S1), &(Cb * Ab * &S1)]);
        // (5.11): rank[LĀ; C̄; C̄Ā; L] = rank[C̄; C̄Ā; L].
        let LA = &Lsel * Ab;
        let CA = Cb * Ab;
        let r1 = checks::rank(&checks::vstack(&[&LA, Cb, &CA, &Lsel]));
        let r2 = checks::rank(&checks::vstack(&[Cb, &CA, &Lsel]));
        if r1 != r2 {
            return Err(format!(
                "condition (5.11) of Lemma 5.1 fails: rank[LĀ; C̄; C̄Ā; L] = {r1} ≠ rank[C̄; C̄Ā; L] = {r2}"
            ));
        }
        let Php = pinv(&Phi);
        let I2p = DMatrix::identity(2 * p, 2 * p);
        let Proj = &I2p - &Phi * &Php;
        let PsiPhiPinv = &Psi * &Php;
        let M1 = &Lsel * Ab * &S1 - &PsiPhiPinv * &Omega;
        let M2 = &Proj * &Omega;
        let mut Pi = DMatrix::zeros(2 * p, p);
        Pi.view_mut((p, 0), (p, p)).fill_with_identity();
        let H1 = &PsiPhiPinv * &Pi;
        let H2 = &Proj * &Pi;
        let Hbar1 = &H1 * Cb - &Lsel;
        // (5.15) ⇔ (M₂, M₁) detectable (Lemma 5.2): needed for a Hurwitz M = M₁ − ZM₂.
        if let Err(bad) = checks::detectable(&M1, &M2) {
            return Err(format!(
                "condition (5.15) of Lemma 5.2 fails: (M₂, M₁) is not detectable (modes {}); at s = 0 this is \
                 rank[C̄; C̄Ā] < rank[C̄; C̄Ā; L], so the faults cannot be separated by a reduced-order ASUIO",
                fmt_complex(&bad)
            ));
        }
        Ok(ReducedOrder {
            Lsel,
            Phi,
            Psi,
            Omega,
            M1,
            M2,
            H1,
            H2,
            Hbar1,
            PsiPhiPinv,
            Proj,
        })
    }

    /// Gains for a design matrix Z ((q+q₁) × 2p), (5.22)–(5.23).
    pub fn gains(&self, model: &Chapter5Model, Z: &DMatrix<f64>) -> ReducedGains {
        let p = model.p();
        let M = &self.M1 - Z * &self.M2;
        let H = &self.H1 + Z * &self.H2;
        let T1H = &self.PsiPhiPinv + Z * &self.Proj;
        let T1 = T1H.columns(0, p).into_owned();
        let R = &T1 + &M * &H;
        let T = &self.Lsel - &H * &model.Cbar;
        let G = &T * &model.Bbar;
        let W1 = &self.Hbar1 + Z * &self.H2 * &model.Cbar;
        ReducedGains { M, G, R, H, T, W1 }
    }

    /// max |·| of the residuals of (5.6), (5.7), (5.8).
    pub fn relation_residual(model: &Chapter5Model, g: &ReducedGains, Lsel: &DMatrix<f64>) -> f64 {
        let r6 = &g.M * &g.T + &g.R * &model.Cbar - &g.T * &model.Abar;
        let r7 = &g.T + &g.H * &model.Cbar - Lsel;
        let r8 = &g.G - &g.T * &model.Bbar;
        r6.amax().max(r7.amax()).max(r8.amax())
    }
}

/// max |·| of the residuals of (5.55)–(5.57) for full-order gains.
pub fn full_order_residual(
    model: &Chapter5Model,
    Mo: &DMatrix<f64>,
    Go: &DMatrix<f64>,
    Lo: &DMatrix<f64>,
    Ho: &DMatrix<f64>,
) -> f64 {
    let nb = model.nb();
    let Th = DMatrix::identity(nb, nb) - Ho * &model.Cbar;
    // L₁ = L_o − M_oH_o; (5.55) ΘĀ − L₁C̄ − M_o = 0; (5.56) ΘB̄ − G_o = 0.
    let L1 = Lo - Mo * Ho;
    let r55 = &Th * &model.Abar - &L1 * &model.Cbar - Mo;
    let r56 = &Th * &model.Bbar - Go;
    r55.amax().max(r56.amax())
}

/// Block sizes of an LMI whose uncertainty blocks may be absent.
struct Layout {
    sizes: Vec<usize>,
    names: Vec<&'static str>,
}

impl Layout {
    fn new() -> Self {
        Layout {
            sizes: vec![],
            names: vec![],
        }
    }
    fn add(&mut self, name: &'static str, size: usize) -> Option<usize> {
        (size > 0).then(|| {
            self.sizes.push(size);
            self.names.push(name);
            self.sizes.len() - 1
        })
    }
    fn matrix(&self) -> BlockMatrix {
        BlockMatrix::with_sizes(&self.sizes).names(&self.names)
    }
}

/// A necessary condition of (5.40), checked before the solve so that an infeasible plant is
/// reported by its cause instead of by the solver's stall (Clarabel often ends such
/// problems in NumericalError, not in a certificate of infeasibility).
///
/// With V an orthonormal basis of ker Bᵀ and Y₁ = 0 (so Γ₁ = I − BB† = VVᵀ), restrict the
/// principal block [x | w₁ | z_x] of (5.40) to V: the −BR₁ terms vanish (VᵀB = 0) and
/// VᵀPΓ₁ = P_⊥Vᵀ with P_⊥ = VᵀPV ≻ 0, **whatever P̂ and β**, so (5.40) requires
/// `He(P_⊥A_⊥) + P_⊥VᵀM₀M₀ᵀVP_⊥ + Vᵀ(2N₀ᵀN₀ + C_sxᵀC_sx)V ≺ 0`, A_⊥ = VᵀAV (the sliding
/// motion of s₁ = B†x). By the bounded-real lemma that holds for some P_⊥ ≻ 0 iff A_⊥ is
/// Hurwitz and `‖[√2N₀; C_sx]V (sI − A_⊥)⁻¹ VᵀM₀‖∞ < 1`. Returns that norm's attained
/// lower bound (None without uncertainty, with Y₁ ≠ 0, or if A_⊥ is not Hurwitz, which the
/// sliding-motion check reports).
pub fn theorem_5_2_necessary_norm(
    model: &Chapter5Model,
    Y: &DMatrix<f64>,
    Csx: &DMatrix<f64>,
) -> Option<f64> {
    if Y.amax() != 0.0 {
        return None;
    }
    ker_bt_norm(model, Csx)
}

/// `‖[√2N₀; C_x]V(sI − VᵀAV)⁻¹VᵀM₀‖∞` (attained lower bound) for V = ker Bᵀ; None without
/// uncertainty, for m = n, or if VᵀAV is not Hurwitz. For Theorem 5.3 a value < 1 proves its
/// block [x | w₁ | z_x] on ker Bᵀ feasible (VᵀΓ₂ = Vᵀ, take P_o = VP_⊥Vᵀ + c·BBᵀ), so the LMI
/// test of [`theorem_5_3_necessary_t`] is needed only when it is ≥ 1.
fn ker_bt_norm(model: &Chapter5Model, Csx: &DMatrix<f64>) -> Option<f64> {
    let u = model.unc.as_ref()?;
    let n = model.n();
    if checks::rank(&model.B) >= n {
        return None;
    }
    let V = kernel_of_transpose(&model.B);
    let Aperp = V.transpose() * &model.A * &V;
    let Cw = checks::vstack(&[&(&u.N * 2f64.sqrt()), Csx]) * &V;
    let Bw = V.transpose() * &u.M;
    let sys = StateSpace::strictly_proper(Aperp.clone(), Bw, Cw).ok()?;
    if crate::certificate::max_real_eigenvalue(&Aperp).ok()? >= 0.0 {
        return None;
    }
    crate::certificate::hinf::hinf_hamiltonian(&sys, 1e-6, 200)
        .ok()
        .map(|h| h.lower)
}

/// An orthonormal basis of ker Bᵀ: the eigenvectors of the projector I − BB† with
/// eigenvalue 1 (B of full column rank m < n).
fn kernel_of_transpose(B: &DMatrix<f64>) -> DMatrix<f64> {
    let n = B.nrows();
    let Proj = DMatrix::identity(n, n) - B * pinv(B);
    let e = Proj.symmetric_eigen();
    let cols: Vec<_> = e
        .eigenvalues
        .iter()
        .enumerate()
        .filter(|(_, l)| **l > 0.5)
        .map(|(i, _)| e.eigenvectors.column(i).into_owned())
        .collect();
    DMatrix::from_columns(&cols)
}

/// The same necessary condition for (5.70) (Theorem 5.3): the block [x | w₁ | z_x]
/// restricted to V (ker Bᵀ, where −BX₁ vanishes) must be negative definite for some
/// P_o ≻ 0. Here P_o stays a general matrix (VᵀP_oΓ₂ does not factor without P_oB = BP̂_o),
/// so the test is the small LMI `max t` s.t. P_o ⪰ margin·I, t ≤ 1,
/// `[Vᵀ(He(P_oΓ₂A) + 2N₀ᵀN₀ + C_oxᵀC_ox)V, VᵀP_oΓ₂M₀; ★, −I] ⪯ −t·I`; t* < 0 means (5.70) is
/// infeasible whatever X₁, X₂, X₃, P̂_o and β. Returns t* (None without uncertainty or
/// when the small problem is not solved).
pub fn theorem_5_3_necessary_t(
    model: &Chapter5Model,
    N2: &DMatrix<f64>,
    Cox: &DMatrix<f64>,
    margin: f64,
    settings: &crate::lmi::SolverSettings,
) -> Option<f64> {
    let u = model.unc.as_ref()?;
    let n = model.n();
    if checks::rank(&model.B) >= n {
        return None;
    }
    let V = kernel_of_transpose(&model.B);
    let (k, rm) = (V.ncols(), u.M.ncols());
    let Vt = V.transpose();
    let G2 = DMatrix::identity(n, n) - &model.B * N2 * &model.C;
    let mut pr = Problem::new("necessary block of (5.70) on ker Bᵀ");
    let P = pr.symmetric("Po", n).ok()?;
    let t = pr.scalar("t").ok()?;
    pr.add_positive_definite("Po ≻ 0", family::POSITIVITY, P, margin)
        .ok()?;
    let c11 = &Vt * (u.N.transpose() * &u.N * 2.0 + Cox.transpose() * Cox) * &V;
    let b11 = he(P * &(&G2 * &model.A)).left_mul(&Vt).right_mul(&V)
        + Expr::from(c11)
        + t.times_identity(k);
    let b12 = (P * &(&G2 * &u.M)).left_mul(&Vt);
    let b22 = -Expr::identity(rm) + t.times_identity(rm);
    let bm = BlockMatrix::with_sizes(&[k, rm])
        .names(&["x on ker Bᵀ", "w1"])
        .block(0, 0, b11)
        .block(0, 1, b12)
        .block(1, 1, b22);
    pr.add_negative_semidefinite("block of (5.70)", family::THEOREM_5_3, bm)
        .ok()?;
    pr.add_scalar_inequality(
        "t ≤ 1",
        family::THEOREM_5_3,
        t.expr(),
        crate::lmi::Inequality::LessEq,
        1.0,
    )
    .ok()?;
    pr.maximize(t).ok()?;
    pr.solve(settings).ok()?.scalar(t).ok()
}

/// The Theorem 5.2 problem (5.49)–(5.51).
#[derive(Clone, Debug)]
pub struct Theorem52 {
    /// Problem.
    pub problem: Problem,
    /// P (n × n).
    pub P: MatVar,
    /// P̂ (m × m).
    pub Phat: MatVar,
    /// Q ((q+q₁) square).
    pub Q: MatVar,
    /// R₁ = P̂K_s.
    pub R1: MatVar,
    /// R₂ = QZ.
    pub R2: MatVar,
    /// γ̄ = γ².
    pub gamma_bar: ScalarVar,
    /// β of (5.50).
    pub beta: ScalarVar,
}

/// K = P̂⁻¹X (5.40)/(5.70) and Z = Q⁻¹Y.
fn solve_left(A: &DMatrix<f64>, B: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>, LmiError> {
    A.clone()
        .lu()
        .solve(B)
        .ok_or_else(|| LmiError::Invalid(format!("{what} is singular")))
}

impl Theorem52 {
    /// (K_s, Z) = (P̂⁻¹R₁, Q⁻¹R₂).
    pub fn gains(&self, sol: &Solution) -> Result<(DMatrix<f64>, DMatrix<f64>), LmiError> {
        let Ks = solve_left(&sol.matrix(self.Phat)?, &sol.matrix(self.R1)?, "P̂")?;
        let Z = solve_left(&sol.matrix(self.Q)?, &sol.matrix(self.R2)?, "Q")?;
        Ok((Ks, Z))
    }
}

/// (5.49)–(5.51): min α γ̄ + β s.t. (5.40) (χ₁₂ = −PF₁, see the module doc), (5.50), P, Q ≻ 0.
/// Block order [x | e_s | d̄ | w₁ | w₂ | z_x | z_e] (w₁, w₂ only with uncertainty).
#[allow(clippy::too_many_arguments)]
pub fn theorem_5_2(
    model: &Chapter5Model,
    ro: &ReducedOrder,
    N1: &DMatrix<f64>,
    Csx: &DMatrix<f64>,
    Cse: &DMatrix<f64>,
    alpha: f64,
    margin: f64,
) -> Result<Theorem52, LmiError> {
    let (n, m, p, q, q1, l) = (
        model.n(),
        model.m(),
        model.p(),
        model.q(),
        model.q1(),
        model.l(),
    );
    let ne = q + q1;
    let nd = l + q + q1;
    let (A, B) = (&model.A, &model.B);
    let G1 = DMatrix::identity(n, n) - B * N1;
    let mut F1 = DMatrix::zeros(n, ne);
    F1.view_mut((0, 0), (n, q)).copy_from(&model.Fa);
    let mut D1 = DMatrix::zeros(n, nd);
    D1.view_mut((0, 0), (n, l)).copy_from(&(&G1 * &model.D));
    let mut problem = Problem::new("simultaneous, Theorem 5.2 (5.49)");
    let P = problem.symmetric("P", n)?;
    let Phat = problem.full("Phat", m, m)?;
    let Q = problem.symmetric("Q", ne)?;
    let R1 = problem.full("R1", m, n)?;
    let R2 = problem.full("R2", ne, 2 * p)?;
    let gamma_bar = problem.scalar("gamma_bar")?;
    let beta = problem.scalar("beta")?;
    problem.add_positive_definite("P ≻ 0", family::POSITIVITY, P, margin)?;
    problem.add_positive_definite("Q ≻ 0", family::POSITIVITY, Q, margin)?;
    let rm = model.unc.as_ref().map(|u| u.M.ncols()).unwrap_or(0);
    let mut lay = Layout::new();
    let ix = lay.add("x", n).expect("n > 0");
    let ie = lay.add("e_s", ne).expect("q + q1 > 0");
    let id = lay.add("d̄", nd).expect("nd > 0");
    let iw1 = lay.add("w1", rm);
    let iw2 = lay.add("w2", rm);
    let izx = lay.add("z_x", Csx.nrows()).expect("C_sx has rows");
    let ize = lay.add("z_e", Cse.nrows()).expect("C_se has rows");
    // W₁-weighted observer terms QH̄₁ + R₂H₂C̄.
    let QW = Q * &ro.Hbar1 + R2 * &(&ro.H2 * &model.Cbar);
    let mut chi11 = he(P * &(&G1 * A) - B * R1);
    if let Some(u) = &model.unc {
        chi11 = chi11 + Expr::from(u.N.transpose() * &u.N * 2.0);
    }
    let mut bm = lay
        .matrix()
        .block(ix, ix, chi11)
        .block(ix, ie, -(P * &F1))
        .block(ix, id, P * &D1)
        .block(ix, izx, Csx.transpose())
        .block(ie, ie, he(Q * &ro.M1 - R2 * &ro.M2))
        .block(ie, id, QW.clone().right_mul(&model.Dbar))
        .block(ie, ize, Cse.transpose())
        .block(id, id, -gamma_bar.times_identity(nd))
        .block(izx, izx, -Expr::identity(Csx.nrows()))
        .block(ize, ize, -Expr::identity(Cse.nrows()));
    if let (Some(u), Some(w1), Some(w2), Some(Mb)) = (&model.unc, iw1, iw2, &model.Mbar) {
        bm = bm
            .block(ix, w1, P * &(&G1 * &u.M))
            .block(ie, w2, QW.right_mul(Mb))
            .block(w1, w1, -Expr::identity(rm))
            .block(w2, w2, -Expr::identity(rm));
    }
    problem.add_negative_definite("(5.40)", family::THEOREM_5_2, bm, margin)?;
    add_relaxation(&mut problem, P, Phat, beta, B)?;
    problem.minimize(gamma_bar.expr() * alpha + beta.expr())?;
    Ok(Theorem52 {
        problem,
        P,
        Phat,
        Q,
        R1,
        R2,
        gamma_bar,
        beta,
    })
}

/// (5.50)/(5.81): [βI_n, PB − BP̂; ★, βI_m] ⪰ 0 and β ≥ 0.
fn add_relaxation(
    problem: &mut Problem,
    P: MatVar,
    Phat: MatVar,
    beta: ScalarVar,
    B: &DMatrix<f64>,
) -> Result<(), LmiError> {
    let (n, m) = B.shape();
    let bm = BlockMatrix::with_sizes(&[n, m])
        .names(&["n", "m"])
        .block(0, 0, beta.times_identity(n))
        .block(0, 1, P * B - B * Phat)
        .block(1, 1, beta.times_identity(m));
    problem.add_positive_semidefinite("(5.50)", family::RELAXATION, bm)?;
    problem.add_scalar_inequality(
        "β ≥ 0",
        family::RELAXATION,
        beta.expr(),
        crate::lmi::Inequality::GreaterEq,
        0.0,
    )?;
    Ok(())
}

/// The Theorem 5.3 problem (5.80)–(5.82).
#[derive(Clone, Debug)]
pub struct Theorem53 {
    /// Problem.
    pub problem: Problem,
    /// P_o.
    pub P: MatVar,
    /// P̂_o.
    pub Phat: MatVar,
    /// Q_o.
    pub Q: MatVar,
    /// X₁ = P̂_oK_o.
    pub X1: MatVar,
    /// X₂ = Q_oH_o.
    pub X2: MatVar,
    /// X₃ = Q_oL₁.
    pub X3: MatVar,
    /// γ̄.
    pub gamma_bar: ScalarVar,
    /// β.
    pub beta: ScalarVar,
}

/// Full-order observer and controller from a Theorem 5.3 solution.
#[derive(Clone, Debug)]
pub struct FullOrderGains {
    /// K_o.
    pub Ko: DMatrix<f64>,
    /// H_o.
    pub Ho: DMatrix<f64>,
    /// L₁.
    pub L1: DMatrix<f64>,
    /// M_o = ΘĀ − L₁C̄.
    pub Mo: DMatrix<f64>,
    /// G_o = ΘB̄.
    pub Go: DMatrix<f64>,
    /// L_o = L₁ + M_oH_o.
    pub Lo: DMatrix<f64>,
    /// Θ = I − H_oC̄.
    pub Theta: DMatrix<f64>,
}

impl Theorem53 {
    /// K_o = P̂_o⁻¹X₁, H_o = Q_o⁻¹X₂, L₁ = Q_o⁻¹X₃ and the derived observer matrices.
    pub fn gains(&self, model: &Chapter5Model, sol: &Solution) -> Result<FullOrderGains, LmiError> {
        let Ko = solve_left(&sol.matrix(self.Phat)?, &sol.matrix(self.X1)?, "P̂_o")?;
        let Qo = sol.matrix(self.Q)?;
        let Ho = solve_left(&Qo, &sol.matrix(self.X2)?, "Q_o")?;
        let L1 = solve_left(&Qo, &sol.matrix(self.X3)?, "Q_o")?;
        Ok(full_order_from(model, Ko, Ho, L1))
    }
}

/// The Sect. 5.4.1 relations from (K_o, H_o, L₁).
pub fn full_order_from(
    model: &Chapter5Model,
    Ko: DMatrix<f64>,
    Ho: DMatrix<f64>,
    L1: DMatrix<f64>,
) -> FullOrderGains {
    let nb = model.nb();
    let Theta = DMatrix::identity(nb, nb) - &Ho * &model.Cbar;
    let Mo = &Theta * &model.Abar - &L1 * &model.Cbar;
    let Go = &Theta * &model.Bbar;
    let Lo = &L1 + &Mo * &Ho;
    FullOrderGains {
        Ko,
        Ho,
        L1,
        Mo,
        Go,
        Lo,
        Theta,
    }
}

/// Γ₂, F₂ (for a given K_o), D₂ and D̄₁ of (5.66)–(5.67).
pub struct OutputFeedbackData {
    /// Γ₂ = I − BN₂C.
    pub Gamma2: DMatrix<f64>,
    /// D₂ = [Γ₂D, 0, 0, −BN₂F_s] (n × (l+q+2q₁)).
    pub D2: DMatrix<f64>,
    /// D̄₁ = [D̄ 0] (n+q+q₁ × (l+q+2q₁)).
    pub Dbar1: DMatrix<f64>,
}

impl OutputFeedbackData {
    /// From the model and N₂.
    pub fn new(model: &Chapter5Model, N2: &DMatrix<f64>) -> Self {
        let (n, q, q1, l, nb) = (model.n(), model.q(), model.q1(), model.l(), model.nb());
        let nd = l + q + 2 * q1;
        let Gamma2 = DMatrix::identity(n, n) - &model.B * N2 * &model.C;
        let mut D2 = DMatrix::zeros(n, nd);
        D2.view_mut((0, 0), (n, l)).copy_from(&(&Gamma2 * &model.D));
        D2.view_mut((0, l + q + q1), (n, q1))
            .copy_from(&(-(&model.B * N2 * &model.Fs)));
        let mut Dbar1 = DMatrix::zeros(nb, nd);
        Dbar1
            .view_mut((0, 0), (nb, l + q + q1))
            .copy_from(&model.Dbar);
        OutputFeedbackData { Gamma2, D2, Dbar1 }
    }
}

/// (5.80)–(5.82): min α γ̄ + β s.t. (5.70), (5.81), P_o, Q_o ≻ 0.
/// Block order [x | e_o | d̃₂ | w₁ | w₂ | z_x | z_e].
#[allow(clippy::too_many_arguments)]
pub fn theorem_5_3(
    model: &Chapter5Model,
    N2: &DMatrix<f64>,
    Cox: &DMatrix<f64>,
    Coe: &DMatrix<f64>,
    alpha: f64,
    margin: f64,
) -> Result<Theorem53, LmiError> {
    let (n, m, p, q, q1) = (model.n(), model.m(), model.p(), model.q(), model.q1());
    let nb = model.nb();
    let od = OutputFeedbackData::new(model, N2);
    let nd = od.D2.ncols();
    let (A, B, Ab, Cb) = (&model.A, &model.B, &model.Abar, &model.Cbar);
    let mut problem = Problem::new("simultaneous, Theorem 5.3 (5.80)");
    let P = problem.symmetric("Po", n)?;
    let Phat = problem.full("Phat_o", m, m)?;
    let Q = problem.symmetric("Qo", nb)?;
    let X1 = problem.full("X1", m, n)?;
    let X2 = problem.full("X2", nb, p)?;
    let X3 = problem.full("X3", nb, p)?;
    let gamma_bar = problem.scalar("gamma_bar")?;
    let beta = problem.scalar("beta")?;
    problem.add_positive_definite("Po ≻ 0", family::POSITIVITY, P, margin)?;
    problem.add_positive_definite("Qo ≻ 0", family::POSITIVITY, Q, margin)?;
    let rm = model.unc.as_ref().map(|u| u.M.ncols()).unwrap_or(0);
    let mut lay = Layout::new();
    let ix = lay.add("x", n).expect("n > 0");
    let ie = lay.add("e_o", nb).expect("nb > 0");
    let id = lay.add("d̃2", nd).expect("nd > 0");
    let iw1 = lay.add("w1", rm);
    let iw2 = lay.add("w2", rm);
    let izx = lay.add("z_x", Cox.nrows()).expect("C_ox has rows");
    let ize = lay.add("z_e", Coe.nrows()).expect("C_oe has rows");
    // χ₁₂ = [BX₁, P_oF_a, 0] = P_oF₂ (with P_oB = BP̂_o).
    let mut Sx = DMatrix::zeros(n, nb); // selects e_x
    Sx.view_mut((0, 0), (n, n)).fill_with_identity();
    let mut Sf = DMatrix::zeros(q, nb); // selects e_fa
    Sf.view_mut((0, n), (q, q)).fill_with_identity();
    let chi12 = (B * X1).right_mul(&Sx) + P * &(&model.Fa * &Sf);
    let QT = Q - X2 * Cb; // Q_oΘ
    let mut chi11 = he(P * &(&od.Gamma2 * A) - B * X1);
    if let Some(u) = &model.unc {
        chi11 = chi11 + Expr::from(u.N.transpose() * &u.N * 2.0);
    }
    let mut bm = lay
        .matrix()
        .block(ix, ix, chi11)
        .block(ix, ie, chi12)
        .block(ix, id, P * &od.D2)
        .block(ix, izx, Cox.transpose())
        .block(ie, ie, he(Q * Ab - X2 * &(Cb * Ab) - X3 * Cb))
        .block(ie, id, QT.clone().right_mul(&od.Dbar1))
        .block(ie, ize, Coe.transpose())
        .block(id, id, -gamma_bar.times_identity(nd))
        .block(izx, izx, -Expr::identity(Cox.nrows()))
        .block(ize, ize, -Expr::identity(Coe.nrows()));
    if let (Some(u), Some(w1), Some(w2), Some(Mb)) = (&model.unc, iw1, iw2, &model.Mbar) {
        bm = bm
            .block(ix, w1, P * &(&od.Gamma2 * &u.M))
            .block(ie, w2, QT.right_mul(Mb))
            .block(w1, w1, -Expr::identity(rm))
            .block(w2, w2, -Expr::identity(rm));
    }
    let _ = q1;
    problem.add_negative_definite("(5.70)", family::THEOREM_5_3, bm, margin)?;
    add_relaxation(&mut problem, P, Phat, beta, B)?;
    problem.minimize(gamma_bar.expr() * alpha + beta.expr())?;
    Ok(Theorem53 {
        problem,
        P,
        Phat,
        Q,
        X1,
        X2,
        X3,
        gamma_bar,
        beta,
    })
}

/// The equivalent closed loop a theorem claims a bound for, as (A, B, C) with states
/// [x; e]: (5.37) for Theorem 5.2 (e = e_s, estimate − true), (5.67) for Theorem 5.3
/// (e = e_o, true − estimate), with a frozen ΔA (zero for the nominal loop).
pub struct EquivalentLoop {
    /// State matrix.
    pub A: DMatrix<f64>,
    /// Input matrix of d̄ (d̃₂).
    pub B: DMatrix<f64>,
    /// [C_x 0; 0 C_e].
    pub C: DMatrix<f64>,
}

/// (5.37) with e_s = ẑ − z: ẋ = (Γ₁A − BK_s + Γ₁ΔA)x − F₁e_s + D₁d̄,
/// ė_s = W₁[ΔA x; 0] + Me_s + W₁D̄d̄.
pub fn reduced_equivalent_loop(
    model: &Chapter5Model,
    N1: &DMatrix<f64>,
    Ks: &DMatrix<f64>,
    g: &ReducedGains,
    dA: &DMatrix<f64>,
    Csx: &DMatrix<f64>,
    Cse: &DMatrix<f64>,
) -> EquivalentLoop {
    let (n, q, l) = (model.n(), model.q(), model.l());
    let ne = g.M.nrows();
    let nd = model.Dbar.ncols();
    let G1 = DMatrix::identity(n, n) - &model.B * N1;
    let mut A = DMatrix::zeros(n + ne, n + ne);
    A.view_mut((0, 0), (n, n))
        .copy_from(&(&G1 * (&model.A + dA) - &model.B * Ks));
    let mut F1 = DMatrix::zeros(n, ne);
    F1.view_mut((0, 0), (n, q)).copy_from(&model.Fa);
    A.view_mut((0, n), (n, ne)).copy_from(&(-F1));
    A.view_mut((n, 0), (ne, n))
        .copy_from(&(g.W1.columns(0, n) * dA));
    A.view_mut((n, n), (ne, ne)).copy_from(&g.M);
    let mut B = DMatrix::zeros(n + ne, nd);
    B.view_mut((0, 0), (n, l)).copy_from(&(&G1 * &model.D));
    B.view_mut((n, 0), (ne, nd))
        .copy_from(&(&g.W1 * &model.Dbar));
    EquivalentLoop {
        A,
        B,
        C: checks::blkdiag(&[Csx, Cse]),
    }
}

/// (5.67): ẋ = (Γ₂A − BK_o + Γ₂ΔA)x + F₂e_o + D₂d̃₂, ė_o = Θ[ΔA x; 0] + M_oe_o + ΘD̄₁d̃₂.
pub fn full_equivalent_loop(
    model: &Chapter5Model,
    N2: &DMatrix<f64>,
    g: &FullOrderGains,
    dA: &DMatrix<f64>,
    Cox: &DMatrix<f64>,
    Coe: &DMatrix<f64>,
) -> EquivalentLoop {
    let (n, q, nb) = (model.n(), model.q(), model.nb());
    let od = OutputFeedbackData::new(model, N2);
    let nd = od.D2.ncols();
    let mut A = DMatrix::zeros(n + nb, n + nb);
    A.view_mut((0, 0), (n, n))
        .copy_from(&(&od.Gamma2 * (&model.A + dA) - &model.B * &g.Ko));
    A.view_mut((0, n), (n, n)).copy_from(&(&model.B * &g.Ko));
    A.view_mut((0, 2 * n), (n, q)).copy_from(&model.Fa);
    A.view_mut((n, 0), (nb, n))
        .copy_from(&(g.Theta.columns(0, n) * dA));
    A.view_mut((n, n), (nb, nb)).copy_from(&g.Mo);
    let mut B = DMatrix::zeros(n + nb, nd);
    B.view_mut((0, 0), (n, nd)).copy_from(&od.D2);
    B.view_mut((n, 0), (nb, nd))
        .copy_from(&(&g.Theta * &od.Dbar1));
    EquivalentLoop {
        A,
        B,
        C: checks::blkdiag(&[Cox, Coe]),
    }
}

// ---- Options -------------------------------------------------------------------------

/// Which theorem: state feedback with the reduced-order ASUIO (Theorem 5.2) or output
/// feedback with the full-order ASUIO (Theorem 5.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feedback {
    /// Theorem 5.2.
    State,
    /// Theorem 5.3.
    Output,
}

/// `[simultaneous]` design options (chapter 5). Defaults are the book's Example 1 settings.
///
/// `smoothing_width` θ₀ replaces the unit vector s/‖s‖ of (5.27)/(5.61) by s/(‖s‖ + θ₀).
/// θ₀ = 0 is the book's discontinuous law: in a sampled loop s then chatters around 0 with
/// an amplitude of order ϱ·T·‖N B‖ and the command switches by ±ϱ every sample. θ₀ > 0 is a
/// boundary layer: inside ‖s‖ ≲ θ₀ the law is a high-gain linear feedback ϱ/θ₀, the command
/// is smooth, and s converges to a neighbourhood of size O(θ₀·‖δ‖/ϱ) instead of to 0 — so a
/// wider layer trades the exactness of the sliding motion (and η̂ keeps growing slowly at
/// rate σ‖s‖) for a chatter-free command (measured in `tests/ch5_simultaneous.rs`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimultaneousOptions {
    /// Y₁ (5.25) / Y₂ (5.59), m × n / m × p (default 0, i.e. N₁ = B†, N₂ = (CB)†; the
    /// book's Example 1 uses every entry 0.5, whose sliding motion is unstable for the DC
    /// motor — see [`sliding_motion`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub Y: Option<Vec<Vec<f64>>>,
    /// C_sx / C_ox (default I).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub Cx: Option<Vec<Vec<f64>>>,
    /// C_se / C_oe (default 0.1·I for Theorem 5.2 and I for Theorem 5.3, the book's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub Ce: Option<Vec<Vec<f64>>>,
    /// Weight α of min α γ̄ + β (5.49)/(5.80) (default 10).
    pub alpha: f64,
    /// ε of ϱ = η̂ + ε (default: the book's ε_s1 = 0.3079 / ε_s2 = 0.0364).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epsilon: Option<f64>,
    /// Adaptation rate σ (default: the book's σ₁ = 2 / σ₂ = 0.1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// Width θ₀ of the smooth unit vector (default 1e-3; 0 = discontinuous).
    pub smoothing_width: f64,
    /// Compensate the estimated faults (true) or run the book's "nominal control"
    /// comparator (false): same gains, no −E f̂_a term, no sensor-fault correction.
    pub compensate: bool,
}

impl Default for SimultaneousOptions {
    fn default() -> Self {
        SimultaneousOptions {
            Y: None,
            Cx: None,
            Ce: None,
            alpha: 10.0,
            epsilon: None,
            sigma: None,
            smoothing_width: 1e-3,
            compensate: true,
        }
    }
}

impl SimultaneousOptions {
    /// Checks the scalar settings; errors name the key.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |k: &str, v: f64| (k.to_string(), format!("must be finite and ≥ 0, got {v}"));
        for (k, v) in [
            ("simultaneous.alpha", Some(self.alpha)),
            ("simultaneous.epsilon", self.epsilon),
            ("simultaneous.sigma", self.sigma),
            ("simultaneous.smoothing_width", Some(self.smoothing_width)),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(k, v));
                }
            }
        }
        Ok(())
    }
}

fn opt_matrix(
    key: &str,
    rows: &Option<Vec<Vec<f64>>>,
    shape: (usize, usize),
    default: DMatrix<f64>,
) -> Result<DMatrix<f64>, String> {
    let Some(r) = rows else { return Ok(default) };
    let nr = r.len();
    let nc = r.first().map(|x| x.len()).unwrap_or(0);
    let cols_ok = r.iter().all(|x| x.len() == nc);
    if !cols_ok || nc != shape.1 || (shape.0 != usize::MAX && nr != shape.0) {
        return Err(format!(
            "option {key} is {nr}×{nc}, expected {}×{}",
            if shape.0 == usize::MAX {
                "k".to_string()
            } else {
                shape.0.to_string()
            },
            shape.1
        ));
    }
    if r.iter().flatten().any(|v| !v.is_finite()) {
        return Err(format!("option {key} has a non-finite entry"));
    }
    Ok(DMatrix::from_fn(nr, nc, |i, j| r[i][j]))
}

// ---- Design --------------------------------------------------------------------------

use super::strategies::{
    eigs, generator, CertificateReport, Ctx, Design, DesignError, RobustCheck,
};
use crate::certificate::{HinfOptions, StateSpace};
use crate::gains::{CertificateRecord, ControllerGains, Gains, ObserverGains, Provenance, Rows};
use crate::runtime::smc_loop::SmcLoopGains;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Deterministic unit-norm F₀ samples (±I and seeded random), as the other strategies use.
fn uncertainty_samples(rm: usize, rn: usize) -> Vec<DMatrix<f64>> {
    let mut out = vec![DMatrix::identity(rm, rn), -DMatrix::identity(rm, rn)];
    let mut rng = crate::lmi::testbed::SeededRng::new(0xF7C5);
    for _ in 0..8 {
        let G = rng.normal_matrix(rm, rn);
        let s = G.clone().singular_values().max();
        out.push(G / s.max(1e-300));
    }
    out
}

/// The chapter 5 design (strategies `simultaneous-state`, `simultaneous-output`, and
/// `simultaneous` on a linear model = Theorem 5.3): assumption checks, the single LMI
/// problem, γ fixed (1 + slack)·γ̄* and regularised with β capped, gains, certificate.
pub(super) fn design(ctx: &mut Ctx<'_>, feedback: Feedback) -> Result<Design, DesignError> {
    let dm = ctx.dm;
    let so = ctx.opts.simultaneous.clone();
    so.validate()
        .map_err(|(k, m)| ctx.unsupported(format!("option {k} {m}")))?;
    let model = Chapter5Model::new(dm, ctx.unc.clone());
    let mut notes = model
        .check_assumptions(feedback == Feedback::Output)
        .map_err(|e| ctx.unsupported(e))?;
    let (n, m, p, q) = (model.n(), model.m(), model.p(), model.q());
    let q1 = model.q1();
    let nb = model.nb();
    let ne = match feedback {
        Feedback::State => q + q1,
        Feedback::Output => nb,
    };
    let um = |e: String| ctx.unsupported(e);
    let ycols = if feedback == Feedback::State { n } else { p };
    let Y = opt_matrix(
        "simultaneous.Y",
        &so.Y,
        (m, ycols),
        DMatrix::zeros(m, ycols),
    )
    .map_err(um)?;
    let Cx = opt_matrix(
        "simultaneous.Cx",
        &so.Cx,
        (usize::MAX, n),
        DMatrix::identity(n, n),
    )
    .map_err(|e| ctx.unsupported(e))?;
    let ce_default = match feedback {
        Feedback::State => DMatrix::identity(ne, ne) * 0.1,
        Feedback::Output => DMatrix::identity(ne, ne),
    };
    let Ce = opt_matrix("simultaneous.Ce", &so.Ce, (usize::MAX, ne), ce_default)
        .map_err(|e| ctx.unsupported(e))?;
    if Cx.nrows() == 0 || Ce.nrows() == 0 {
        return Err(ctx.unsupported("the performance weights need at least one row".into()));
    }
    let margin = ctx.opts.margin();
    // The sliding motion s ≡ 0 must be stable (it does not depend on K).
    let Nx = match feedback {
        Feedback::State => switching_matrix(&model.B, &Y),
        Feedback::Output => switching_matrix(&(&model.C * &model.B), &Y) * &model.C,
    };
    let sm = sliding_motion(&model.A, &model.B, &Nx);
    let sm_max = sm.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max);
    if sm_max >= 0.0 {
        return Err(ctx.unsupported(format!(
            "the sliding motion on s = 0 ({}) is unstable for this Y (eigenvalues {}): on the surface the \
             motion is (I − BN)A restricted to ker N whatever K is; choose Y (option simultaneous.Y) so that it is Hurwitz",
            if feedback == Feedback::State { "s₁ = N₁x, (5.25)" } else { "s₂ = N₂Cx, (5.59)" },
            fmt_complex(&sm)
        )));
    }
    notes.push(format!(
        "sliding motion on s = 0: eigenvalues {{{}}}",
        fmt_complex(&sm)
    ));
    if feedback == Feedback::State {
        if let Some(h) = theorem_5_2_necessary_norm(&model, &Y, &Cx) {
            if h >= 1.0 {
                return Err(ctx.unsupported(format!(
                    "(5.40) of Theorem 5.2 is infeasible for this plant: its block [x | w₁ | z_x] restricted to \
                     ker Bᵀ needs ‖[√2N₀; C_sx]V(sI − VᵀAV)⁻¹VᵀM₀‖∞ < 1 (bounded-real lemma; no P̂, β or R₁ \
                     enters there), but it is {h:.4}: the sliding motion VᵀAV is too lightly damped for the \
                     uncertainty M₀, N₀ and the weight C_sx"
                )));
            }
            notes.push(format!(
                "necessary condition of (5.40) on ker Bᵀ: ‖[√2N₀; C_sx]V(sI − VᵀAV)⁻¹VᵀM₀‖∞ = {h:.4} < 1"
            ));
        }
    }
    let cheap_ok =
        feedback == Feedback::Output && ker_bt_norm(&model, &Cx).is_some_and(|h| h < 1.0);
    if feedback == Feedback::Output && cheap_ok {
        notes.push(
            "necessary condition of (5.70) on ker Bᵀ holds: ‖[√2N₀; C_ox]V(sI − VᵀAV)⁻¹VᵀM₀‖∞ < 1"
                .into(),
        );
    } else if feedback == Feedback::Output {
        let N2 = switching_matrix(&(&model.C * &model.B), &Y);
        if let Some(t) = theorem_5_3_necessary_t(&model, &N2, &Cx, margin, &ctx.settings) {
            if t < -1e-3 {
                return Err(ctx.unsupported(format!(
                    "(5.70) of Theorem 5.3 is infeasible for this plant: its block [x | w₁ | z_x] restricted to \
                     ker Bᵀ (where −BX₁ vanishes) cannot be made negative definite by any P_o ≻ 0 \
                     (max t with the block ⪯ −t·I is {t:.4}); the loop on ker Bᵀ is too lightly damped \
                     for the uncertainty M₀, N₀ and the weight C_ox"
                )));
            }
            notes.push(format!(
                "necessary condition of (5.70) on ker Bᵀ: max t with its [x | w₁ | z_x] block ⪯ −t·I is {t:.4} ≥ 0"
            ));
        }
    }
    let built = match feedback {
        Feedback::State => {
            let ro = ReducedOrder::new(&model).map_err(|e| ctx.unsupported(e))?;
            let N1 = switching_matrix(&model.B, &Y);
            let t = theorem_5_2(&model, &ro, &N1, &Cx, &Ce, so.alpha, margin)
                .map_err(ctx.model("(5.49)"))?;
            Built::State(Box::new(t), Box::new(ro), N1)
        }
        Feedback::Output => {
            let N2 = switching_matrix(&(&model.C * &model.B), &Y);
            let t = theorem_5_3(&model, &N2, &Cx, &Ce, so.alpha, margin)
                .map_err(ctx.model("(5.80)"))?;
            Built::Output(Box::new(t), N2)
        }
    };
    let (step, problem, gamma_bar, beta, lyap, gain) = match &built {
        Built::State(t, ..) => (
            "(5.49) Theorem 5.2",
            t.problem.clone(),
            t.gamma_bar,
            t.beta,
            t.Q,
            t.R2,
        ),
        Built::Output(t, _) => (
            "(5.80) Theorem 5.3",
            t.problem.clone(),
            t.gamma_bar,
            t.beta,
            t.Q,
            t.X3,
        ),
    };
    let opt = ctx.solve(step, &problem)?;
    let gb_star = opt.scalar(gamma_bar).map_err(ctx.model(step))?;
    let beta_star = opt.scalar(beta).map_err(ctx.model(step))?;
    let mut gamma_optimal = BTreeMap::new();
    gamma_optimal.insert("simultaneous".to_string(), gb_star.max(0.0).sqrt());
    notes.push(format!(
        "{step}: optimum γ = √γ̄ = {:.6}, β = {beta_star:.3e} (β ≈ 0: P B = B P̂ holds to solver tolerance)",
        gb_star.max(0.0).sqrt()
    ));
    let pairs = match &built {
        Built::State(t, ..) => [(t.P, t.R1), (t.Q, t.R2)],
        Built::Output(t, _) => [(t.P, t.X1), (t.Q, t.X3)],
    };
    let _ = (lyap, gain);
    let sol = regularise_pairs(ctx, step, &problem, &opt, gamma_bar, beta, &pairs)?;
    let gb = sol.scalar(gamma_bar).map_err(ctx.model(step))?;
    let gamma_s = gb.max(0.0).sqrt();
    let mut gamma = BTreeMap::new();
    gamma.insert("simultaneous".to_string(), gamma_s);
    let beta_v = sol.scalar(beta).map_err(ctx.model(step))?;

    // Gains and the loop section.
    let mfail = |e: LmiError| ctx.model(step)(e);
    let Bp = pinv(&model.B);
    let E = &Bp * &model.Fa; // E₁ = E₂ = B†F_a
    let q1_true = dm.q1();
    let mut Ssf = DMatrix::zeros(q1, ne);
    let sf0 = ne - q1;
    for i in 0..q1 {
        Ssf[(i, sf0 + i)] = 1.0;
    }
    let mut Sfa = DMatrix::zeros(q, ne);
    let fa0 = ne - q1 - q;
    for i in 0..q {
        Sfa[(i, fa0 + i)] = 1.0;
    }
    let fault_rows: Vec<usize> = (fa0..fa0 + q).collect();
    let sensor_fault_rows: Vec<usize> = (sf0..sf0 + q1_true).collect();
    let (smc, Acl, Mobs, relation_residual, eq_loop, kind) = match &built {
        Built::State(t, ro, N1) => {
            let (Ks, Z) = t.gains(&sol).map_err(mfail)?;
            let g = ro.gains(&model, &Z);
            let res = ReducedOrder::relation_residual(&model, &g, &ro.Lsel);
            let Cp = pinv(&model.C);
            let (Xz, Xy) = if so.compensate {
                (-(&Cp * &model.Fs * &Ssf), Cp.clone())
            } else {
                (DMatrix::zeros(n, ne), Cp.clone())
            };
            let Kf = if so.compensate {
                -&E
            } else {
                DMatrix::zeros(m, q)
            };
            let G1 = DMatrix::identity(n, n) - &model.B * N1;
            let eql = reduced_equivalent_loop(&model, N1, &Ks, &g, &DMatrix::zeros(n, n), &Cx, &Ce);
            let smc = SmcLoopGains {
                kind: "reduced-order-asuio".into(),
                M: Rows::from_matrix(&g.M),
                G: Rows::from_matrix(&g.G),
                L: Rows::from_matrix(&g.R),
                H: Rows::from_matrix(&g.H),
                Sz: Rows::from_matrix(&(N1 * &Xz)),
                Sy: Rows::from_matrix(&(N1 * &Xy)),
                Xz: Rows::from_matrix(&Xz),
                Xy: Rows::from_matrix(&Xy),
                fault_rows: fault_rows.clone(),
                sensor_fault_rows: sensor_fault_rows.clone(),
                // u_l = −(K_s + N₁A)x̂ − E f̂_a: see the module doc (equivalent control).
                K: Rows::from_matrix(&(-(&Ks + N1 * &model.A))),
                Kf: Rows::from_matrix(&Kf),
                epsilon: so.epsilon.unwrap_or(0.3079),
                sigma: so.sigma.unwrap_or(2.0),
                theta0: so.smoothing_width,
            };
            let Acl = &G1 * &model.A - &model.B * &Ks;
            (smc, Acl, g.M.clone(), res, eql, "reduced-order-asuio")
        }
        Built::Output(t, N2) => {
            let g = t.gains(&model, &sol).map_err(mfail)?;
            let Ko = g.Ko.clone();
            let res = full_order_residual(&model, &g.Mo, &g.Go, &g.Lo, &g.Ho);
            let mut Xz = DMatrix::zeros(n, ne);
            Xz.view_mut((0, 0), (n, n)).fill_with_identity();
            let (Sz, Kf) = if so.compensate {
                (-(N2 * &model.Fs * &Ssf), -&E)
            } else {
                (DMatrix::zeros(m, ne), DMatrix::zeros(m, q))
            };
            let od = OutputFeedbackData::new(&model, N2);
            let eql = full_equivalent_loop(&model, N2, &g, &DMatrix::zeros(n, n), &Cx, &Ce);
            let smc = SmcLoopGains {
                kind: "full-order-asuio".into(),
                M: Rows::from_matrix(&g.Mo),
                G: Rows::from_matrix(&g.Go),
                L: Rows::from_matrix(&g.Lo),
                H: Rows::from_matrix(&g.Ho),
                Xz: Rows::from_matrix(&Xz),
                Xy: Rows::from_matrix(&DMatrix::zeros(n, p)),
                Sz: Rows::from_matrix(&Sz),
                Sy: Rows::from_matrix(N2),
                fault_rows: fault_rows.clone(),
                sensor_fault_rows: sensor_fault_rows.clone(),
                K: Rows::from_matrix(&(-(&Ko + N2 * &model.C * &model.A))),
                Kf: Rows::from_matrix(&Kf),
                epsilon: so.epsilon.unwrap_or(0.0364),
                sigma: so.sigma.unwrap_or(0.1),
                theta0: so.smoothing_width,
            };
            let Acl = &od.Gamma2 * &model.A - &model.B * &Ko;
            (smc, Acl, g.Mo.clone(), res, eql, "full-order-asuio")
        }
    };

    // Certificate: the equivalent closed loop (5.37)/(5.67) rebuilt from the gains.
    let cert_err = |what: &str, e| DesignError::Certificate {
        strategy: ctx.strategy.name().into(),
        what: what.into(),
        cause: e,
    };
    let sys = StateSpace::strictly_proper(eq_loop.A.clone(), eq_loop.B.clone(), eq_loop.C.clone())
        .map_err(|e| cert_err("equivalent loop", e))?;
    let c = crate::certificate::check_bound(&sys, gamma_s, 1e-4, &HinfOptions::default())
        .map_err(|e| cert_err("equivalent loop (5.37)/(5.67)", e))?;
    let h = c
        .hinf_hamiltonian_upper
        .unwrap_or(f64::NAN)
        .max(c.hinf_sweep.unwrap_or(f64::NAN));
    let mut hinf = BTreeMap::new();
    let mut claimed = BTreeMap::new();
    let mut margin_map = BTreeMap::new();
    hinf.insert("equivalent loop".to_string(), h);
    claimed.insert("equivalent loop".to_string(), gamma_s);
    margin_map.insert("equivalent loop".to_string(), gamma_s - h);
    let robust = ctx.unc.as_ref().map(|u| {
        let samples = uncertainty_samples(u.M.ncols(), u.N.nrows());
        let mut stable = 0;
        let mut worst = f64::NEG_INFINITY;
        for F0 in &samples {
            let dA = &u.M * F0 * &u.N;
            let mut A = eq_loop.A.clone();
            let (Gx, We) = match &built {
                Built::State(_, _, N1) => (
                    DMatrix::identity(n, n) - &model.B * N1,
                    // x-columns of W₁ = HC̄ − L: H C.
                    smc.H.to_matrix("H", ne, p).map(|H| H * &model.C),
                ),
                Built::Output(_, N2) => (
                    DMatrix::identity(n, n) - &model.B * N2 * &model.C,
                    // x-columns of Θ = I − H_oC̄: I − H_oC (top block), −H_oC below.
                    smc.H.to_matrix("H", nb, p).map(|H| {
                        let mut T = -(H * &model.C);
                        for i in 0..n {
                            T[(i, i)] += 1.0;
                        }
                        T
                    }),
                ),
            };
            let We = We.unwrap_or_else(|_| DMatrix::zeros(ne, n));
            let mut blk = A.view_mut((0, 0), (n, n));
            blk += &Gx * &dA;
            let mut blk = A.view_mut((n, 0), (ne, n));
            blk += &We * &dA;
            let mr = crate::certificate::max_real_eigenvalue(&A).unwrap_or(f64::INFINITY);
            worst = worst.max(mr);
            stable += (mr < 0.0) as usize;
        }
        RobustCheck {
            samples: samples.len(),
            stable,
            worst_max_real_eigenvalue: worst,
        }
    });
    if let Some(r) = &robust {
        if r.stable < r.samples {
            return Err(DesignError::Unstable {
                strategy: ctx.strategy.name().into(),
                max_real: r.worst_max_real_eigenvalue,
            });
        }
    }
    if relation_residual
        > 1e-6 * (1.0 + smc.M.0.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs())))
    {
        return Err(ctx.unsupported(format!(
            "the recovered observer violates its gain relations by {relation_residual:.3e}"
        )));
    }
    // The loop with the boundary layer active is ẋ = (ΓA − BK − kBN)x near s = 0, with
    // k = ϱ/θ₀ growing as η̂ adapts: k = 0 is (5.32)/(5.66), k → ∞ the sliding motion.
    // Check the way between on a log grid.
    let mut worst_k = (f64::NEG_INFINITY, 0.0);
    for i in 0..=40 {
        let k = if i == 0 {
            0.0
        } else {
            10f64.powf(-2.0 + 0.2 * (i - 1) as f64)
        };
        let Ak = &Acl - &model.B * &Nx * k;
        let mr = crate::certificate::max_real_eigenvalue(&Ak).unwrap_or(f64::INFINITY);
        if mr > worst_k.0 {
            worst_k = (mr, k);
        }
    }
    if worst_k.0 >= 0.0 {
        return Err(DesignError::Unstable {
            strategy: ctx.strategy.name().into(),
            max_real: worst_k.0,
        });
    }
    notes.push(format!(
        "boundary-layer loop ΓA − BK − kBN Hurwitz for k ∈ {{0}} ∪ [1e-2, 1e6] (worst max Re λ = {:.4} at k = {:.3e})",
        worst_k.0, worst_k.1
    ));
    let certificate = CertificateReport {
        hurwitz: c.hurwitz,
        max_real_eigenvalue: c.max_real_eigenvalue,
        hinf,
        claimed,
        margin: margin_map,
        robust,
        relation_residual,
        notes: vec![
            format!(
                "equivalent closed loop ({}) rebuilt from the gains with ΔA = 0: Hurwitz and H∞ norm d̄ → [C_x x; C_e e] ≤ γ (Hamiltonian method)",
                if feedback == Feedback::State { "5.37" } else { "5.67" }
            ),
            "robust samples: the same loop with ΔA = M₀F₀N₀ for ‖F₀‖ = 1 (±I and seeded random) must be Hurwitz".into(),
            format!("relaxation β = {beta_v:.3e} at the returned gains; the loop certified is the real one, whatever β"),
            "the equivalent loop assumes the sliding motion (s ≡ 0) the adaptive law reaches; the switching term is not part of the linear check".into(),
        ],
    };
    let mut eigenvalues = BTreeMap::new();
    eigenvalues.insert("controller".to_string(), eigs(&Acl));
    eigenvalues.insert("observer".to_string(), eigs(&Mobs));
    eigenvalues.insert("composite".to_string(), eigs(&eq_loop.A));
    if !so.compensate {
        notes.push("compensate = false: the book's nominal comparator (no −E f̂_a, no sensor-fault correction)".into());
    }
    notes.append(&mut ctx.notes);
    let statuses = ctx
        .solved
        .iter()
        .map(|s| format!("{}: {}", s.step, s.info.status))
        .collect();
    let obs_state_rows = if feedback == Feedback::Output {
        (0..n).collect()
    } else {
        vec![]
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
            kind: kind.into(),
            N: smc.M.clone(),
            G: smc.G.clone(),
            L: smc.L.clone(),
            H: smc.H.clone(),
            state_rows: obs_state_rows,
            fault_rows: fault_rows.clone(),
            sensor_fault_rows: sensor_fault_rows.clone(),
            Ng: None,
        },
        controller: ControllerGains {
            K: smc.K.clone(),
            Kf: smc.Kf.clone(),
            sliding: None,
        },
        loop_settings: Default::default(),
        pitch: None,
        smc: Some(smc),
        adaptive: None,
    };
    Ok(ctx.certified(gains, gamma, gamma_optimal, certificate, eigenvalues, notes))
}

/// The eigenvalues of the sliding motion of s = N x ≡ 0 (N B = I): ẋ = (I − BN)A x on
/// ker N, whose dimension is n − m. `N(I − BN)A = 0`, so ker N is invariant and the motion
/// is `Vᵀ(I − BN)A V` for an orthonormal basis V of ker N.
///
/// **Why this is checked (a book inconsistency).** (5.31)–(5.32) define the "equivalent
/// control" as the usual one *plus* u_l, so the equivalent loop (5.32) keeps −BK. But if the
/// switching term holds s ≡ 0 (what the reaching analysis (5.28)–(5.30) proves), then
/// ṡ = 0 and the total input is −N(Ax + …): K cancels and the motion is the one computed
/// here. With the book's Y₁ = [0.5 0.5] on the DC motor, N₁ = [0.05 −0.5] and this motion
/// is +42.16 (unstable): measured, the loop then drifts away with η̂ (x ≈ [5, 9] after 25 s)
/// exactly like the book's "nominal" Fig. 5.6. We therefore require a Hurwitz sliding motion
/// and default to Y = 0 (N = B†), for which it is the unactuated dynamics (−2.219 for the
/// DC motor); the LMI and its certificate (5.37)/(5.67) are kept as the book has them.
pub fn sliding_motion(
    A: &DMatrix<f64>,
    B: &DMatrix<f64>,
    N: &DMatrix<f64>,
) -> Vec<nalgebra::Complex<f64>> {
    let n = A.nrows();
    let G = DMatrix::identity(n, n) - B * N;
    let r = checks::rank(N);
    // ker N = range of the projector I − N†N (eigenvalues 1 on it, 0 elsewhere).
    let P = DMatrix::identity(n, n) - pinv(N) * N;
    let e = P.symmetric_eigen();
    let mut cols = Vec::new();
    for (i, l) in e.eigenvalues.iter().enumerate() {
        if *l > 0.5 {
            cols.push(e.eigenvectors.column(i).into_owned());
        }
    }
    debug_assert_eq!(cols.len(), n - r);
    if cols.is_empty() {
        return vec![];
    }
    let V = DMatrix::from_columns(&cols);
    checks::eigenvalues(&(V.transpose() * G * A * &V))
}

/// The feasibility.md recipe for both halves of the single LMI at once (the generic
/// [`Ctx::regularised`] conditions one Lyapunov/gain pair and left P, K_s free: measured
/// K_s = −7299 with a −1.5e5 pole, which no sampled loop survives). With γ̄ fixed at
/// (1 + slack)·γ̄* and β ≤ max(10β*, 1e-6) (so the relaxed equality is not traded away):
/// 1. maximise t with V ⪰ t·I and V ⪯ 10·max(λ_max(V*), 1)·I for both Lyapunov variables;
/// 2. keep V ⪰ ½t₁·I and minimise Σ‖X‖₂ of the gain numerators (R₁, R₂ / X₁, X₃).
///
/// A stage that fails leaves the previous solution (the certificate judges the gains).
fn regularise_pairs(
    ctx: &mut Ctx<'_>,
    step: &str,
    problem: &Problem,
    opt: &Solution,
    gamma_bar: ScalarVar,
    beta: ScalarVar,
    pairs: &[(MatVar, MatVar)],
) -> Result<Solution, DesignError> {
    use crate::lmi::{Inequality, FAMILY_REGULARISATION as FR};
    let fam = FR;
    let gb = opt.scalar(gamma_bar).map_err(ctx.model(step))?;
    let b = opt.scalar(beta).map_err(ctx.model(step))?;
    let mut base = problem.clone();
    let m = ctx.model(step);
    base.add_equality(
        "γ̄ fixed",
        fam,
        gamma_bar.expr() - Expr::scalar_constant((1.0 + ctx.opts.slack()) * gb.max(1e-12)),
    )
    .map_err(&m)?;
    base.add_scalar_inequality(
        "β ≤ cap",
        fam,
        beta.expr(),
        Inequality::LessEq,
        (10.0 * b).max(1e-6),
    )
    .map_err(&m)?;
    for (i, (V, _)) in pairs.iter().enumerate() {
        let cap = 10.0
            * opt
                .matrix(*V)
                .map_err(&m)?
                .symmetric_eigenvalues()
                .max()
                .max(1.0);
        let k = V.rows();
        base.add_positive_semidefinite(
            &format!("V{i} ⪯ cap·I"),
            fam,
            Expr::from(DMatrix::identity(k, k) * cap) - V.expr(),
        )
        .map_err(&m)?;
    }
    let mut s1 = base.clone();
    s1.set_name(&format!("{} (regularised, stage 1)", problem.name()));
    let t = s1.scalar("regularisation t").map_err(&m)?;
    for (i, (V, _)) in pairs.iter().enumerate() {
        s1.add_positive_semidefinite(
            &format!("V{i} ⪰ t·I"),
            fam,
            V.expr() - t.times_identity(V.rows()),
        )
        .map_err(&m)?;
    }
    s1.maximize(t).map_err(&m)?;
    drop(m);
    let step1 = format!("{step} (regularised, stage 1)");
    let sol1 = match ctx.solve(&step1, &s1) {
        Ok(s) => s,
        Err(e) => {
            ctx.notes
                .push(format!("{step1} failed ({e}); using the min-γ solution"));
            return Ok(opt.clone());
        }
    };
    let m = ctx.model(step);
    let t1 = sol1.scalar(t).map_err(&m)?;
    let mut s2 = base;
    s2.set_name(&format!("{} (regularised, stage 2)", problem.name()));
    let mut obj = Expr::scalar_constant(0.0);
    for (i, (V, X)) in pairs.iter().enumerate() {
        s2.add_positive_semidefinite(
            &format!("V{i} ⪰ ½t₁·I"),
            fam,
            V.expr() - Expr::from(DMatrix::identity(V.rows(), V.rows()) * (0.5 * t1)),
        )
        .map_err(&m)?;
        let tau = s2.scalar(&format!("‖X{i}‖ bound")).map_err(&m)?;
        let bm = BlockMatrix::new(2)
            .block(0, 0, tau.times_identity(X.rows()))
            .block(0, 1, *X)
            .block(1, 1, tau.times_identity(X.cols()));
        s2.add_positive_semidefinite(&format!("‖X{i}‖ ≤ τ"), fam, bm)
            .map_err(&m)?;
        obj = obj + tau.expr();
    }
    s2.minimize(obj).map_err(&m)?;
    drop(m);
    let step2 = format!("{step} (regularised, stage 2)");
    match ctx.solve(&step2, &s2) {
        Ok(s) => Ok(s),
        Err(e) => {
            ctx.notes
                .push(format!("{step2} failed ({e}); using stage 1"));
            Ok(sol1)
        }
    }
}

enum Built {
    State(Box<Theorem52>, Box<ReducedOrder>, DMatrix<f64>),
    Output(Box<Theorem53>, DMatrix<f64>),
}

#[cfg(test)]
mod tests {
    use super::*;
    use plants::models::builtin;

    #[test]
    fn dc_motor_structure_of_the_reduced_order_parametrisation() {
        // Digest §13 / claim 15.1–15.2: LĀ = 0 ⇒ Ψ = 0, M₁ = 0, H₁ = 0; det[C̄; C̄Ā] ≈ 17.7515;
        // the single invariant zero of (A, [F_a 0], C, [0 F_s]) is −K_m/J_i ≈ −4.4379.
        let dm = builtin("dc-motor").unwrap().design_model();
        let model = Chapter5Model::new(&dm, None);
        let ro = ReducedOrder::new(&model).unwrap();
        assert!(ro.Psi.amax() < 1e-12 && ro.M1.amax() < 1e-12 && ro.H1.amax() < 1e-12);
        let cc = checks::vstack(&[&model.Cbar, &(&model.Cbar * &model.Abar)]);
        let det = cc.view((0, 0), (4, 4)).into_owned().determinant();
        assert!((det.abs() - 17.7515).abs() < 1e-3, "det = {det}");
        let notes = model.check_assumptions(true).unwrap();
        assert!(notes.iter().any(|n| n.contains("-4.4379")), "{notes:?}");
        // Any Z satisfies (5.6)–(5.8) identically.
        let Z = DMatrix::from_fn(2, 4, |i, j| (i as f64 + 1.0) * 0.3 - j as f64 * 0.7);
        let g = ro.gains(&model, &Z);
        assert!(ReducedOrder::relation_residual(&model, &g, &ro.Lsel) < 1e-12);
        assert!((&g.W1 + &g.T).amax() < 1e-12);
        // N₁ = [0.05 −0.5], Γ₁ = [0 10; 0 1] for Y₁ = [0.5 0.5].
        let N1 = switching_matrix(&model.B, &DMatrix::from_element(1, 2, 0.5));
        assert!((N1[(0, 0)] - 0.05).abs() < 1e-12 && (N1[(0, 1)] + 0.5).abs() < 1e-12);
    }

    /// A = [−a 0.3; 0.2 −1], B = [0; 1], C = I, M₀ = N₀ = 0.1·I: ker Bᵀ = span e₁, the
    /// sliding motion is −a and the necessary norm of (5.40) is 0.1·√(1 + 2·0.01)/a.
    fn lightly_damped_sliding_motion(a: f64) -> DesignModel {
        use plants::design::{col, mat};
        let mut dm = DesignModel::linear(
            mat(&[&[-a, 0.3], &[0.2, -1.0]]),
            col(&[0.0, 1.0]),
            DMatrix::identity(2, 2),
        );
        dm.D = col(&[0.3, 0.1]);
        dm.D2 = DMatrix::zeros(2, 1);
        dm.F = col(&[0.0, 0.5]);
        dm.fault_names = vec!["fa".into()];
        dm.Fs = col(&[1.0, -1.0]);
        dm.sensor_fault_names = vec!["fs".into()];
        dm.M = Some(DMatrix::identity(2, 2) * 0.1);
        dm.N = Some(DMatrix::identity(2, 2) * 0.1);
        dm
    }

    #[test]
    fn necessary_condition_of_5_40_matches_the_bounded_real_norm_and_the_solver() {
        for (a, feasible) in [(0.05, false), (0.5, true)] {
            let dm = lightly_damped_sliding_motion(a);
            let unc = Uncertainty {
                M: dm.M.clone().unwrap(),
                N: dm.N.clone().unwrap(),
            };
            let model = Chapter5Model::new(&dm, Some(unc));
            let (Y, Csx) = (DMatrix::zeros(1, 2), DMatrix::identity(2, 2));
            let h = theorem_5_2_necessary_norm(&model, &Y, &Csx).unwrap();
            let expected = 0.1 * 1.02f64.sqrt() / a;
            assert!(
                (h - expected).abs() < 1e-6 * expected,
                "a = {a}: {h} vs {expected}"
            );
            // The solver agrees: (5.49) without the pre-check is infeasible iff h ≥ 1.
            let ro = ReducedOrder::new(&model).unwrap();
            let N1 = switching_matrix(&model.B, &Y);
            let Cse = DMatrix::identity(2, 2) * 0.1;
            let t = theorem_5_2(&model, &ro, &N1, &Csx, &Cse, 10.0, 1e-7).unwrap();
            let settings = crate::design::DesignOptions::default().settings();
            assert_eq!(t.problem.solve(&settings).is_ok(), feasible, "a = {a}");
            // With C = I the (5.70) block on ker Bᵀ is the same one: t* < 0 iff h ≥ 1.
            let ts = theorem_5_3_necessary_t(&model, &N1, &Csx, 1e-7, &settings).unwrap();
            assert_eq!(ts >= 0.0, feasible, "a = {a}: t* = {ts}");
            let r = crate::design::design(
                &dm,
                "lightly-damped",
                crate::design::Strategy::SimultaneousState,
                &Default::default(),
            );
            match r {
                Ok(_) => assert!(feasible, "a = {a}: designed"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(!feasible, "a = {a}: {e}");
                    assert!(e.contains("(5.40) of Theorem 5.2 is infeasible"), "{e}");
                }
            }
        }
    }

    #[test]
    fn unmatched_and_unobservable_plants_name_the_failing_assumption() {
        let mut dm = builtin("dc-motor").unwrap().design_model();
        dm.F = plants::design::col(&[0.0, 1.0]);
        let e = Chapter5Model::new(&dm, None)
            .check_assumptions(true)
            .unwrap_err();
        assert!(
            e.contains("Assumption 5.1") && e.contains("not matched"),
            "{e}"
        );
        let mut dm = builtin("dc-motor").unwrap().design_model();
        dm.C = plants::design::mat(&[&[1.0, 0.0]]);
        dm.Fs = plants::design::mat(&[&[1.0]]);
        dm.D2 = DMatrix::zeros(1, 1);
        dm.output_map = vec![0];
        let e = Chapter5Model::new(&dm, None)
            .check_assumptions(true)
            .unwrap_err();
        assert!(e.contains("Assumption 5.2"), "{e}");
    }
}
