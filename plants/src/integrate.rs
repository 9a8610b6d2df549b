//! Fixed-step classical Runge–Kutta (RK4) for plant models.
//!
//! Why RK4 at a fixed step: the simulator and the emulator must be deterministic and
//! allocation-free per step, and lockstep HIL advances by exactly one control period at a
//! time. RK4's global error is O(h⁴) (tested: halving h shrinks it ~16×). Stiff parts (the
//! wind turbine's drive-train mode, a high-gain observer inside a controller) are handled by
//! sub-stepping: a scenario's `substeps` splits each control period into equal RK4 steps
//! with the input held (zero-order hold). Disturbances and fault-channel signals are
//! evaluated at the stage times, so smooth signals keep fourth-order accuracy.

use crate::plant::Plant;

/// RK4 work buffers for one plant (allocated once).
#[derive(Clone, Debug)]
pub struct Rk4 {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    xt: Vec<f64>,
    d0: Vec<f64>,
    dm: Vec<f64>,
    d1: Vec<f64>,
    f0: Vec<f64>,
    fm: Vec<f64>,
    f1: Vec<f64>,
    /// Time of the last end-point evaluation (`d1`, `f1`), reused as the next start point.
    last_t: Option<f64>,
}

impl Rk4 {
    /// Buffers for `n` states, `l` disturbance channels and `c` fault channels.
    pub fn new(n: usize, l: usize, c: usize) -> Self {
        Rk4 {
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
            xt: vec![0.0; n],
            d0: vec![0.0; l],
            dm: vec![0.0; l],
            d1: vec![0.0; l],
            f0: vec![0.0; c],
            fm: vec![0.0; c],
            f1: vec![0.0; c],
            last_t: None,
        }
    }

    /// If the last step ended at `t`, copy its disturbance values there into `d` and
    /// return true (saves re-evaluating the signals for the measurement at `t`).
    pub fn endpoint_at(&self, t: f64, d: &mut [f64]) -> bool {
        match self.last_t {
            Some(lt) if (lt - t).abs() <= 1e-12 * t.abs().max(1.0) => {
                d.copy_from_slice(&self.d1);
                true
            }
            _ => false,
        }
    }

    /// Forget the cached end-point evaluation (call when the exogenous signals change).
    pub fn invalidate(&mut self) {
        self.last_t = None;
    }

    /// Advance `x` from `t` by `h` with the input `u` held. `exo(t, d, fa)` writes the
    /// disturbance and actuator-fault-channel values at time `t`; it must be a pure
    /// function of `t`, because the end point of one step is reused as the start of the
    /// next (one evaluation in three saved on consecutive steps).
    #[inline]
    pub fn step<P, E>(&mut self, plant: &P, t: f64, h: f64, x: &mut [f64], u: &[f64], exo: &mut E)
    where
        P: Plant + ?Sized,
        E: FnMut(f64, &mut [f64], &mut [f64]),
    {
        let n = x.len();
        if self
            .last_t
            .is_some_and(|lt| (lt - t).abs() <= 1e-12 * t.abs().max(1.0))
        {
            std::mem::swap(&mut self.d0, &mut self.d1);
            std::mem::swap(&mut self.f0, &mut self.f1);
        } else {
            exo(t, &mut self.d0, &mut self.f0);
        }
        exo(t + 0.5 * h, &mut self.dm, &mut self.fm);
        exo(t + h, &mut self.d1, &mut self.f1);
        self.last_t = Some(t + h);
        plant.derivative(t, x, u, &self.d0, &self.f0, &mut self.k1);
        for i in 0..n {
            self.xt[i] = x[i] + 0.5 * h * self.k1[i];
        }
        plant.derivative(t + 0.5 * h, &self.xt, u, &self.dm, &self.fm, &mut self.k2);
        for i in 0..n {
            self.xt[i] = x[i] + 0.5 * h * self.k2[i];
        }
        plant.derivative(t + 0.5 * h, &self.xt, u, &self.dm, &self.fm, &mut self.k3);
        for i in 0..n {
            self.xt[i] = x[i] + h * self.k3[i];
        }
        plant.derivative(t + h, &self.xt, u, &self.d1, &self.f1, &mut self.k4);
        let h6 = h / 6.0;
        for i in 0..n {
            x[i] += h6 * (self.k1[i] + 2.0 * (self.k2[i] + self.k3[i]) + self.k4[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::helicopter::Helicopter;

    #[test]
    fn global_error_shrinks_sixteenfold_when_the_step_halves() {
        // Zero-order-held inputs change the ODE with h, so compare runs that share the
        // input sampling: integrate each 0.02 s input interval with 1, 2, 4 and 256 RK4 steps.
        fn run_sub(sub: usize) -> Vec<f64> {
            let heli = Helicopter::new();
            let mut rk = Rk4::new(6, 2, 0);
            let mut x = vec![0.3, 0.1, 0.0, 0.0, 0.0, 0.0];
            let base = 0.02;
            let h = base / sub as f64;
            for k in 0..100 {
                let t0 = k as f64 * base;
                let u = [3.0 + (2.0 * t0).sin(), 3.0 - 0.5 * (2.0 * t0).sin()];
                for j in 0..sub {
                    let t = t0 + j as f64 * h;
                    let mut exo = |t: f64, d: &mut [f64], _f: &mut [f64]| {
                        d[0] = 0.01 * (10.0 * t).sin();
                        d[1] = 0.01 * (5.0 * t).sin();
                    };
                    rk.step(&heli, t, h, &mut x, &u, &mut exo);
                }
            }
            x
        }
        let reference = run_sub(256);
        let err = |x: &[f64]| {
            x.iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let e1 = err(&run_sub(1));
        let e2 = err(&run_sub(2));
        let e4 = err(&run_sub(4));
        let r1 = e1 / e2;
        let r2 = e2 / e4;
        assert!(e1 > 1e-9, "error too small to measure: {e1}");
        assert!(
            (12.0..20.0).contains(&r1),
            "ratio {r1} (errors {e1:e}, {e2:e})"
        );
        assert!(
            (12.0..20.0).contains(&r2),
            "ratio {r2} (errors {e2:e}, {e4:e})"
        );
    }
}
