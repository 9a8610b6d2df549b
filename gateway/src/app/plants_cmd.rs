//! `ftc-gateway plants [--json]`: the built-in plants with their signals.

use plants::models;
use plants::spec::PlantSpec;
use serde::Serialize;

/// One plant in the listing.
#[derive(Serialize)]
pub struct PlantListing {
    /// The plant's interface (signals, units, limits, parameters).
    #[serde(flatten)]
    pub spec: PlantSpec,
    /// Dimensions of its design model (n, m, p, q, q1, l).
    pub design_model: DesignDims,
}

/// Design-model dimensions.
#[derive(Serialize)]
pub struct DesignDims {
    /// States.
    pub n: usize,
    /// Inputs.
    pub m: usize,
    /// Outputs.
    pub p: usize,
    /// Actuator faults.
    pub q: usize,
    /// Sensor faults.
    pub q1: usize,
    /// Disturbances.
    pub l: usize,
    /// Has a Lipschitz nonlinearity.
    pub nonlinear: bool,
    /// Has norm-bounded uncertainty factors M, N.
    pub uncertain: bool,
}

/// All built-in plants.
pub fn listing() -> Vec<PlantListing> {
    models::BUILTIN
        .iter()
        .map(|n| {
            let p = models::builtin(n).expect("listed plant exists");
            let d = p.design_model();
            PlantListing {
                spec: p.spec().clone(),
                design_model: DesignDims {
                    n: d.n(),
                    m: d.m(),
                    p: d.p(),
                    q: d.q(),
                    q1: d.q1(),
                    l: d.l(),
                    nonlinear: d.nonlinearity.is_some(),
                    uncertain: d.M.is_some(),
                },
            }
        })
        .collect()
}

fn signals(list: &[plants::spec::SignalSpec]) -> String {
    list.iter()
        .map(|s| match (s.min, s.max) {
            (Some(lo), Some(hi)) => format!("{} [{lo:.4}, {hi:.4}]", s.name),
            _ => s.name.clone(),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Human-readable listing.
pub fn render(list: &[PlantListing]) -> String {
    let mut out = String::new();
    for p in list {
        let s = &p.spec;
        let d = &p.design_model;
        out.push_str(&format!(
            "{}\n  {}\n  source: {}\n",
            s.name, s.description, s.source
        ));
        out.push_str(&format!("  states:  {}\n", signals(&s.states)));
        out.push_str(&format!("  inputs:  {}\n", signals(&s.inputs)));
        out.push_str(&format!("  outputs: {}\n", signals(&s.outputs)));
        if !s.disturbances.is_empty() {
            out.push_str(&format!("  disturbances: {}\n", signals(&s.disturbances)));
        }
        if !s.fault_channels.is_empty() {
            let f: Vec<String> = s
                .fault_channels
                .iter()
                .map(|c| format!("{} ({:?})", c.name, c.kind))
                .collect();
            out.push_str(&format!("  fault channels: {}\n", f.join(", ")));
        }
        let params: Vec<String> = s
            .parameters
            .iter()
            .map(|q| format!("{}={}", q.name, q.nominal))
            .collect();
        out.push_str(&format!("  parameters: {}\n", params.join(", ")));
        out.push_str(&format!(
            "  design model: n={} m={} p={} q={} q1={} l={}{}{}\n  sample time: {} s\n\n",
            d.n,
            d.m,
            d.p,
            d.q,
            d.q1,
            d.l,
            if d.nonlinear { ", Lipschitz g(x)" } else { "" },
            if d.uncertain { ", ΔA = M F(t) N" } else { "" },
            s.sample_time_s
        ));
    }
    out
}
