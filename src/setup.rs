//! From a scene to the discretized problem: meshes of every body, the clouds, supports and
//! LME shape functions, the material, and the boundary node sets.

use std::path::Path;

use crate::discretization::{Body, Cloud, DiscretizationError, SearchParams, ShapeFunctions, ShapeParams};
use crate::geometry::{
    mesh_box, mesh_box_structured, mesh_sphere, rain_deposition, read_msh4, read_spheres_csv, settle_bed,
    DiameterDistribution, RainParams, SettleParams, TetMesh,
};
use crate::material::{MaterialData, MaterialError, Thermal};
use crate::physics::boundary::ThermalBoundary;
use crate::physics::boundary::{nodal_areas, surface_vertices, SurfaceSelect};
use crate::physics::thermal::Influence;
use crate::scene::Scene;

/// Why the problem could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// Meshing, search or LME failed beyond recovery.
    #[error("discretization: {0}")]
    Discretization(#[from] DiscretizationError),
    /// Material data unusable.
    #[error("{0}")]
    Material(#[from] MaterialError),
    /// A file named by the scene could not be read.
    #[error("{path}: {reason}")]
    File {
        /// The path.
        path: String,
        /// Why.
        reason: String,
    },
}

/// A meshed body.
#[derive(Debug, Clone)]
pub struct MeshedBody {
    /// Scene name.
    pub name: String,
    /// Its mesh.
    pub mesh: TetMesh,
    /// Global id of its first node.
    pub first_node: u64,
}

/// The discretized problem (all entities; the decomposition selects per-rank subsets).
pub struct Problem {
    /// Bodies in declaration order.
    pub bodies: Vec<MeshedBody>,
    /// Nodes and material points.
    pub cloud: Cloud,
    /// Supports and shape functions.
    pub shape: ShapeFunctions,
    /// Influence domains (transpose of the supports).
    pub influence: Influence,
    /// Thermal material.
    pub material: Thermal,
    /// The material data file it came from (`None` for `material.constant`): the constitutive
    /// model of `physics.mechanics = "full"` reads it.
    pub data: Option<MaterialData>,
    /// Boundary node sets.
    pub boundary: ThermalBoundary,
}

/// Load the scene's material.
pub fn material(scene: &Scene, scene_dir: &Path) -> Result<Thermal, SetupError> {
    let m = &scene.material;
    if let Some(c) = &m.constant {
        let t = Thermal::constant(c.density_kg_m3, c.conductivity_W_mK, c.heat_capacity_J_kgK);
        return Ok(match c.melting_temperature_K {
            Some(tm) => t.with_melting_temperature(tm),
            None => t,
        });
    }
    match material_data(scene, scene_dir)? {
        Some(data) => Ok(Thermal::from_data(&data)?),
        None => Err(SetupError::File { path: "material".into(), reason: "no material data".into() }),
    }
}

/// The scene's material data file (`material.library` or `material.file`); `None` for
/// `material.constant`.
pub fn material_data(scene: &Scene, scene_dir: &Path) -> Result<Option<MaterialData>, SetupError> {
    let m = &scene.material;
    if m.constant.is_some() {
        return Ok(None);
    }
    let data = if let Some(lib) = &m.library {
        MaterialData::library(lib)?
    } else {
        let f = m.file.as_deref().unwrap_or_default();
        let p = scene_dir.join(f);
        let text = std::fs::read_to_string(&p)
            .map_err(|e| SetupError::File { path: p.display().to_string(), reason: e.to_string() })?;
        MaterialData::parse(&p.display().to_string(), &text)?
    };
    Ok(Some(data))
}

/// Mesh every body of the scene, in declaration order: boxes, spheres, meshes, powder (a
/// generated bed or a sphere file).
pub fn mesh_bodies(scene: &Scene, scene_dir: &Path) -> Result<Vec<(String, TetMesh)>, SetupError> {
    let g = &scene.geometry;
    let edge = |own: Option<f64>| own.or(g.edge_length_m).unwrap_or(1.0);
    let mut out = Vec::new();
    for b in &g.boxes {
        let h = edge(b.edge_length_m);
        let mesh = if b.structured {
            mesh_box_structured(b.min_m, b.max_m, h)
        } else {
            mesh_box(b.min_m, b.max_m, h)
        };
        let mut mesh = mesh.map_err(DiscretizationError::from)?;
        if b.jitter > 0.0 {
            jitter_interior(&mut mesh, b.min_m, b.max_m, b.jitter * h, scene.solver.seed);
        }
        out.push((b.name.clone(), mesh));
    }
    for s in &g.spheres {
        out.push((
            s.name.clone(),
            mesh_sphere(s.center_m, s.radius_m, edge(s.edge_length_m)).map_err(DiscretizationError::from)?,
        ));
    }
    for m in &g.meshes {
        let p = scene_dir.join(&m.file);
        let mut mesh = read_msh4(&p).map_err(DiscretizationError::from)?;
        for v in &mut mesh.vertices {
            for x in v.iter_mut() {
                *x *= m.scale_to_m;
            }
        }
        out.push((m.name.clone(), mesh));
    }
    let mut particles = Vec::new();
    let mut particle_edge = None;
    if let Some(pb) = &g.powder {
        use crate::geometry::{BuiltinPacking, DistributionKind};
        let top = g.boxes.iter().map(|b| b.max_m[2]).fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = (pb.diameter_min_m, pb.diameter_max_m);
        let diameters = match pb.distribution {
            DistributionKind::Uniform => DiameterDistribution::Uniform { d_min: lo, d_max: hi },
            DistributionKind::LogNormal => DiameterDistribution::log_normal_from_quantiles(
                pb.d10_m.unwrap_or(f64::NAN),
                pb.d50_m.unwrap_or(f64::NAN),
                pb.d90_m.unwrap_or(f64::NAN),
                lo,
                hi,
            )
            .map_err(DiscretizationError::from)?,
        };
        let seed = pb.seed.unwrap_or(scene.solver.seed);
        let bed = rain_deposition(&RainParams {
            count: pb.count,
            diameters,
            region_min: pb.region_min_m,
            region_max: pb.region_max_m,
            substrate_top: top,
            seed,
        })
        .map_err(DiscretizationError::from)?;
        let bed = match pb.packing {
            BuiltinPacking::Rain => bed,
            BuiltinPacking::Settled => settle_bed(&bed, &SettleParams::default(), seed),
        };
        particles = bed.particles;
        particle_edge = Some(edge(pb.edge_length_m));
    }
    if let Some(f) = &g.spheres_file {
        let p = scene_dir.join(&f.file);
        particles = read_spheres_csv(&p).map_err(DiscretizationError::from)?;
        let h = edge(f.edge_length_m);
        let d_min = 2.0 * particles.iter().map(|q| q.radius).fold(f64::INFINITY, f64::min);
        if h > d_min {
            let key = if f.edge_length_m.is_some() {
                "geometry.spheres_file.edge_length_m"
            } else {
                "geometry.edge_length_m"
            };
            return Err(SetupError::File {
                path: p.display().to_string(),
                reason: format!("{key} = {h} m exceeds the smallest diameter in the file ({d_min} m)"),
            });
        }
        particle_edge = Some(h);
    }
    if let Some(h) = particle_edge {
        for (i, p) in particles.iter().enumerate() {
            let mesh = mesh_sphere(p.center, p.radius, h).map_err(DiscretizationError::from)?;
            out.push((format!("powder.{i}"), mesh));
        }
    }
    Ok(out)
}

/// Displace the vertices strictly inside the box by uniform amounts in [−a, a] per component
/// (counter-based, keyed by vertex index), keeping the faces plane for boundary conditions.
fn jitter_interior(mesh: &mut TetMesh, lo: [f64; 3], hi: [f64; 3], a: f64, seed: u64) {
    use crate::geometry::random::{streams, uniform};
    let tol = 1e-9 * (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    for (i, v) in mesh.vertices.iter_mut().enumerate() {
        if (0..3).all(|k| v[k] > lo[k] + tol && v[k] < hi[k] - tol) {
            for (k, x) in v.iter_mut().enumerate() {
                *x += a * (2.0 * uniform(seed, streams::NODE_JITTER, 3 * i as u64 + k as u64) - 1.0);
            }
        }
    }
}

/// Support search and LME parameters of `discretization.*` (the set-up's; a moved cloud's
/// rebuild adds its volume margin).
pub fn shape_params(scene: &Scene) -> ShapeParams {
    let d = &scene.discretization;
    ShapeParams {
        search: SearchParams {
            alpha_ext: d.alpha_ext,
            c_enla: d.c_enla,
            max_enlargements: d.max_enlarge,
            ..SearchParams::default()
        },
        lme: crate::discretization::LmeParams { gamma: d.gamma_lme, ..Default::default() },
    }
}

/// Build the whole problem of a scene.
pub fn build(scene: &Scene, scene_dir: &Path) -> Result<Problem, SetupError> {
    let data = material_data(scene, scene_dir)?;
    let material = match &data {
        Some(d) => Thermal::from_data(d)?,
        None => material(scene, scene_dir)?,
    };
    let meshes = mesh_bodies(scene, scene_dir)?;
    let bodies: Vec<Body> = meshes
        .iter()
        .map(|(n, m)| Body { name: n.clone(), mesh: m.clone(), density: material.density })
        .collect();
    let cloud = Cloud::from_bodies(&bodies)?;
    let shape = cloud.initial_shape_functions(&shape_params(scene))?;
    let influence = Influence::build(&shape, &cloud.point_gid, cloud.n_nodes());
    let mut first = 0u64;
    let mut mb = Vec::new();
    for (name, mesh) in meshes {
        let n = mesh.vertices.len() as u64;
        mb.push(MeshedBody { name, mesh, first_node: first });
        first += n;
    }
    let boundary = boundary(scene, &mb);
    Ok(Problem { bodies: mb, cloud, shape, influence, material, data, boundary })
}

/// Bodies a scene name refers to: a body, or `powder` for every powder particle.
fn named<'a>(bodies: &'a [MeshedBody], name: &'a str) -> impl Iterator<Item = &'a MeshedBody> + 'a {
    bodies.iter().filter(move |b| b.name == name || (name == "powder" && b.name.starts_with("powder.")))
}

/// Robin, radiation and fixed node sets (global node index = local index on one rank).
pub fn boundary(scene: &Scene, bodies: &[MeshedBody]) -> ThermalBoundary {
    use std::collections::BTreeMap;
    let mut robin: BTreeMap<u32, f64> = BTreeMap::new();
    for r in &scene.boundary.robin {
        for name in &r.bodies {
            for b in named(bodies, name) {
                let sel = SurfaceSelect::from_face(r.face.as_deref(), &b.mesh);
                for (v, a) in nodal_areas(&b.mesh, sel) {
                    *robin.entry((b.first_node + v as u64) as u32).or_insert(0.0) += r.alpha_W_m2K * a;
                }
            }
        }
    }
    let mut fixed: BTreeMap<u32, f64> = BTreeMap::new();
    for f in &scene.boundary.fixed {
        for b in named(bodies, &f.body) {
            let sel = SurfaceSelect::from_face(f.face.as_deref(), &b.mesh);
            for v in surface_vertices(&b.mesh, sel) {
                fixed.insert((b.first_node + v as u64) as u32, f.temperature_K);
            }
        }
    }
    let mut radiation: BTreeMap<u32, f64> = BTreeMap::new();
    for r in &scene.boundary.radiation {
        for name in &r.bodies {
            for b in named(bodies, name) {
                let sel = SurfaceSelect::from_face(r.face.as_deref(), &b.mesh);
                for (v, a) in nodal_areas(&b.mesh, sel) {
                    *radiation.entry((b.first_node + v as u64) as u32).or_insert(0.0) +=
                        crate::physics::terms::STEFAN_BOLTZMANN * r.emissivity * a;
                }
            }
        }
    }
    ThermalBoundary {
        robin: robin.into_iter().collect(),
        ambient: scene.boundary.ambient_K,
        fixed: fixed.into_iter().collect(),
        radiation: radiation.into_iter().filter(|e| e.1 > 0.0).collect(),
    }
}

/// A prescribed displacement component: ū(t) = ū · min(1, t / ramp) (ramp 0: ū from t = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixedComponent {
    /// Node (global index).
    pub node: u32,
    /// Component 0, 1, 2 = x, y, z.
    pub component: usize,
    /// Final value ū [m].
    pub value: f64,
    /// Ramp time [s] (0 = none).
    pub ramp_s: f64,
}

impl FixedComponent {
    /// ū(t).
    pub fn at(&self, t: f64) -> f64 {
        if self.ramp_s > 0.0 {
            self.value * (t / self.ramp_s).min(1.0)
        } else {
            self.value
        }
    }
}

/// Prescribed displacement components of `[[mechanics.fixed]]` in ascending node and
/// component order (a later entry for the same node and component wins).
pub fn fixed_displacements(scene: &Scene, bodies: &[MeshedBody]) -> Vec<FixedComponent> {
    use std::collections::BTreeMap;
    let mut fixed: BTreeMap<(u32, usize), (f64, f64)> = BTreeMap::new();
    for f in scene.mechanics.iter().flat_map(|m| &m.fixed) {
        let comps: Vec<usize> = f.components.chars().filter_map(|c| "xyz".find(c)).collect();
        for b in named(bodies, &f.body) {
            let sel = SurfaceSelect::from_face(f.face.as_deref(), &b.mesh);
            for v in surface_vertices(&b.mesh, sel) {
                for &c in &comps {
                    let key = ((b.first_node + v as u64) as u32, c);
                    fixed.insert(key, (f.displacement_m[c], f.ramp_s.unwrap_or(0.0)));
                }
            }
        }
    }
    fixed
        .into_iter()
        .map(|((node, component), (value, ramp_s))| FixedComponent { node, component, value, ramp_s })
        .collect()
}

/// The wall entries of `[[mechanics.wall]]`: `(node, unit normal, ε_c)` per node of each
/// wall's face, in wall order then ascending node.
pub fn wall_nodes(scene: &Scene, bodies: &[MeshedBody]) -> Vec<(u32, [f64; 3], f64)> {
    let mut out = Vec::new();
    for w in scene.mechanics.iter().flat_map(|m| &m.walls) {
        let len = w.normal.iter().map(|v| v * v).sum::<f64>().sqrt();
        let n = [w.normal[0] / len, w.normal[1] / len, w.normal[2] / len];
        for b in named(bodies, &w.body) {
            let sel = SurfaceSelect::from_face(w.face.as_deref(), &b.mesh);
            let mut vs = surface_vertices(&b.mesh, sel);
            vs.sort_unstable();
            for v in vs {
                out.push(((b.first_node + v as u64) as u32, n, w.penalty_N_m));
            }
        }
    }
    out
}
