//! The model a scene implies: which terms are active and how many dofs a node carries.
//! The solver builds exactly these terms and nothing else.

use crate::scene::{CapacityForm, ConductionForm, Scene, Scheme, SourceModel};

/// One active term of the model.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Term {
    /// Heat conduction (6.3), Galerkin or flux-corrected.
    Conduction(ConductionForm),
    /// Latent heat of melting and vaporization (4.10), in the given capacity form.
    LatentHeat(CapacityForm),
    /// A volumetric or surface laser source (chapter 5).
    LaserSource(SourceModel),
    /// Ray tracing (chapter 7).
    Rays,
    /// Robin penalty boundaries (6.49)–(6.53).
    Robin,
    /// Surface radiation (4.38)₂.
    Radiation,
    /// Fixed-temperature boundaries.
    FixedTemperature,
    /// Thermo-mechanics (6.13)–(6.21).
    Mechanics,
    /// Surface tension by CSF (6.16).
    SurfaceTension,
}

impl std::fmt::Display for Term {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Term::Conduction(ConductionForm::Galerkin) => write!(f, "conduction (6.3), Galerkin"),
            Term::Conduction(ConductionForm::Limited) => {
                write!(f, "conduction (6.3), flux-corrected (discrete maximum principle)")
            }
            Term::LatentHeat(CapacityForm::Enthalpy) => write!(f, "latent heat, enthalpy form"),
            Term::LatentHeat(CapacityForm::Seed) => write!(f, "latent heat, apparent capacity (6.4)"),
            Term::LaserSource(s) => write!(f, "laser source {s:?}"),
            Term::Rays => write!(f, "ray tracing (ch. 7)"),
            Term::Robin => write!(f, "robin boundary (6.49)"),
            Term::Radiation => write!(f, "radiation (4.38)"),
            Term::FixedTemperature => write!(f, "fixed temperature"),
            Term::Mechanics => write!(f, "thermo-mechanics (6.13)"),
            Term::SurfaceTension => write!(f, "surface tension CSF (6.16)"),
        }
    }
}

/// The model of a scene.
#[derive(Debug, Clone)]
pub struct Model {
    /// Active terms in assembly order.
    pub terms: Vec<Term>,
    /// Dofs per node: 1 (θ) or 4 (ux uy uz θ).
    pub dofs_per_node: usize,
    /// Time steps to the end time.
    pub steps: u64,
}

impl Model {
    /// The terms `scene` needs.
    pub fn of(scene: &Scene) -> Self {
        let mut terms = vec![
            Term::Conduction(scene.physics.conduction_form(scene.time.scheme)),
            Term::LatentHeat(scene.physics.capacity),
        ];
        if let Some(l) = &scene.laser {
            terms.push(if l.source == SourceModel::Rays { Term::Rays } else { Term::LaserSource(l.source) });
        }
        if scene.boundary.robin.iter().any(|r| r.alpha_W_m2K > 0.0) {
            terms.push(Term::Robin);
        }
        if scene.boundary.radiation.iter().any(|r| r.emissivity > 0.0) {
            terms.push(Term::Radiation);
        }
        if !scene.boundary.fixed.is_empty() {
            terms.push(Term::FixedTemperature);
        }
        let mechanics = scene.physics.mechanics.is_mechanical();
        if mechanics {
            terms.push(Term::Mechanics);
        }
        if mechanics && scene.physics.surface_tension.is_some() {
            terms.push(Term::SurfaceTension);
        }
        let steps = (scene.time.end_s / scene.time.dt_s - 1e-9).ceil().max(1.0) as u64;
        Self { terms, dofs_per_node: if mechanics { 4 } else { 1 }, steps }
    }

    /// Multi-line description for `check` and the run header.
    pub fn describe(&self, scene: &Scene, ranks: i32) -> String {
        let g = &scene.geometry;
        let names = |v: Vec<&str>| v.join(", ");
        let mut s = String::new();
        s += &format!(
            "  bodies        : {} box ({}), {} sphere ({}), {} mesh ({}){}\n",
            g.boxes.len(),
            names(g.boxes.iter().map(|b| b.name.as_str()).collect()),
            g.spheres.len(),
            names(g.spheres.iter().map(|b| b.name.as_str()).collect()),
            g.meshes.len(),
            names(g.meshes.iter().map(|b| b.name.as_str()).collect()),
            g.powder.as_ref().map(|p| format!(", powder bed of {} particles", p.count)).unwrap_or_default()
        );
        s += &format!(
            "  active terms  : {}\n",
            self.terms.iter().map(|t| t.to_string()).collect::<Vec<_>>().join("; ")
        );
        s += &format!(
            "  dofs per node : {} ({})\n",
            self.dofs_per_node,
            if self.dofs_per_node == 4 { "ux uy uz θ" } else { "θ" }
        );
        let scheme = match scene.time.scheme {
            Scheme::Explicit => "explicit forward Euler (6.9)",
            Scheme::Implicit => "implicit backward Euler",
        };
        s += &format!(
            "  time          : {scheme}, dt = {:e} s, end = {:e} s, {} steps\n",
            scene.time.dt_s, scene.time.end_s, self.steps
        );
        s += &format!("  ranks         : {ranks}\n");
        if !scene.solver.petsc_options.is_empty() {
            s += &format!("  PETSc options : {}\n", scene.solver.petsc_options);
        }
        s
    }
}
