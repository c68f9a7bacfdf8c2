//! Quantities of interest of thermal runs (§8.3): max temperature, molten volume, melt depth,
//! consolidation and equilibrium times, the gap indicator (8.12).

use std::collections::BTreeMap;

/// Running trackers of the thermal QoIs.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ThermalQoi {
    /// Highest nodal temperature seen.
    pub max_temperature: f64,
    /// Lowest nodal temperature seen (undershoots below the initial/ambient temperature reveal
    /// the non-M-matrix conduction operator of OTM on steep gradients).
    pub min_temperature: f64,
    /// Largest molten volume seen (Σ v_p with θ_p ≥ T_m).
    pub molten_volume: f64,
    /// Deepest melt seen below the initial top surface.
    pub melt_depth: f64,
    /// First time after irradiation with every node below T_m (after something melted).
    pub consolidation_time: Option<f64>,
    /// First time after irradiation with θ_max − θ_min < 1 K.
    pub equilibrium_time: Option<f64>,
    /// Gap indicator (8.12) at the end, when the scene defines its box.
    pub gap_indicator: Option<f64>,
    /// Initial top of the part (max node z).
    pub top_z: f64,
    /// Melting temperature used.
    pub melting_temperature: Option<f64>,
    /// Whether anything has melted (consolidation is tracked from then on).
    pub melted: bool,
    /// Global id of the node that reached `min_temperature`.
    pub coldest_node: Option<u64>,
    /// Global id of the node that reached `max_temperature`.
    pub hottest_node: Option<u64>,
    /// Lowest material-point temperature θ_p = Σ N_I θ_I seen.
    pub point_min_temperature: f64,
    /// Highest material-point temperature seen.
    pub point_max_temperature: f64,
    /// Most nodes at once below the initial temperature minus 1 K (the discrete maximum
    /// principle's violation count; heat sources never cool).
    pub max_nodes_below_initial: u64,
}

impl ThermalQoi {
    /// Trackers for a part whose highest node is at `top_z`.
    pub fn new(top_z: f64, melting_temperature: Option<f64>) -> Self {
        Self {
            top_z,
            melting_temperature,
            max_temperature: f64::NEG_INFINITY,
            min_temperature: f64::INFINITY,
            point_max_temperature: f64::NEG_INFINITY,
            point_min_temperature: f64::INFINITY,
            ..Default::default()
        }
    }

    /// Update after a step ending at `t` (`heating_over`: sources are off from now on), from
    /// all nodes and points (one rank).
    pub fn update(
        &mut self,
        t: f64,
        theta_nodes: &[f64],
        theta_p: &[f64],
        point_z: &[f64],
        volume: &[f64],
        heating_over: bool,
    ) {
        let p = QoiPartial::of(theta_nodes, theta_p, point_z, volume, self.melting_temperature);
        self.apply(t, &p, heating_over);
    }

    /// Update from the extrema and molten volume of all nodes and points (on a distributed
    /// run, the reduction over the ranks of each rank's [`QoiPartial`]).
    pub fn apply(&mut self, t: f64, p: &QoiPartial, heating_over: bool) {
        let (lo, hi) = (p.lo, p.hi);
        self.max_temperature = self.max_temperature.max(hi);
        self.min_temperature = self.min_temperature.min(lo);
        if let Some(tm) = self.melting_temperature {
            if p.volume > 0.0 {
                self.melted = true;
                self.molten_volume = self.molten_volume.max(p.volume);
                self.melt_depth = self.melt_depth.max(self.top_z - p.z_min);
            }
            if heating_over && self.melted && self.consolidation_time.is_none() && hi < tm {
                self.consolidation_time = Some(t);
            }
        }
        if heating_over && self.equilibrium_time.is_none() && hi - lo < 1.0 {
            self.equilibrium_time = Some(t);
        }
    }

    /// The QoIs for `summary.json` (unit as key suffix); absent ones are left out.
    pub fn to_map(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("max_temperature_K".into(), self.max_temperature);
        m.insert("min_temperature_K".into(), self.min_temperature);
        m.insert("point_max_temperature_K".into(), self.point_max_temperature);
        m.insert("point_min_temperature_K".into(), self.point_min_temperature);
        m.insert("max_nodes_below_initial".into(), self.max_nodes_below_initial as f64);
        m.insert("molten_volume_m3".into(), self.molten_volume);
        m.insert("melt_depth_m".into(), self.melt_depth);
        if let Some(t) = self.consolidation_time {
            m.insert("consolidation_time_s".into(), t);
        }
        if let Some(t) = self.equilibrium_time {
            m.insert("equilibrium_time_s".into(), t);
        }
        if let Some(g) = self.gap_indicator {
            m.insert("gap_indicator".into(), g);
        }
        m
    }
}

/// What one rank contributes to the QoIs of a step: nodal extrema, molten volume Σ v_p over
/// points with θ_p ≥ T_m, and the lowest molten point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QoiPartial {
    /// Lowest nodal temperature.
    pub lo: f64,
    /// Highest nodal temperature.
    pub hi: f64,
    /// Molten volume.
    pub volume: f64,
    /// Lowest z of a molten point (+∞ when none).
    pub z_min: f64,
}

impl QoiPartial {
    /// The partial of some nodes and points.
    pub fn of(
        theta_nodes: &[f64],
        theta_p: &[f64],
        point_z: &[f64],
        volume: &[f64],
        melting_temperature: Option<f64>,
    ) -> Self {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in theta_nodes {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let mut vol = 0.0;
        let mut z_min = f64::INFINITY;
        if let Some(tm) = melting_temperature {
            for ((&th, &z), &v) in theta_p.iter().zip(point_z).zip(volume) {
                if th >= tm {
                    vol += v;
                    z_min = z_min.min(z);
                }
            }
        }
        Self { lo, hi, volume: vol, z_min }
    }
}

/// Gap indicator (8.12): one minus the metal volume fraction of the box.
pub fn gap_indicator(lo: [f64; 3], hi: [f64; 3], positions: &[[f64; 3]], volume: &[f64]) -> f64 {
    let vbox = (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
    let inside: f64 = positions
        .iter()
        .zip(volume)
        .filter(|(x, _)| (0..3).all(|k| x[k] >= lo[k] && x[k] <= hi[k]))
        .map(|(_, v)| v)
        .sum();
    1.0 - inside / vbox
}
