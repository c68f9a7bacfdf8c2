//! Discretization: meshes → clouds → support search → LME shape functions, checked on every
//! material point of a cube, a sphere, two particles on a plate and a distorted cloud; and the
//! seeded powder-bed packing. Run with `--nocapture` to see the statistics.

use meltpoint::discretization::{
    compute_shape_functions, lme_shape_functions, Body, Cloud, DiscretizationError, LmeParams, SearchParams,
    ShapeFunctions, ShapeParams,
};
use meltpoint::geometry::{
    mesh_box, mesh_sphere, parse_msh4, rain_deposition, DiameterDistribution, RainParams, TetMesh,
};

fn body(name: &str, mesh: TetMesh) -> Body {
    Body { name: name.into(), mesh, density: 7900.0 }
}

fn cube_mesh() -> TetMesh {
    mesh_box([0.0; 3], [1.0; 3], 0.25).unwrap()
}

fn two_particles_on_a_plate() -> Vec<Body> {
    let r = 1.0;
    let plate = mesh_box([-1.5, -1.5, -0.6], [3.5, 1.5, 0.0], 0.45).unwrap();
    let a = mesh_sphere([0.0, 0.0, r], r, 0.4).unwrap();
    let b = mesh_sphere([2.0 * r, 0.0, r], r, 0.4).unwrap();
    vec![body("plate", plate), body("particle-1", a), body("particle-2", b)]
}

/// Checks the LME identities on every material point; returns the worst errors.
fn check_all_points(name: &str, cloud: &Cloud, sf: &ShapeFunctions, params: &LmeParams) {
    assert_eq!(sf.n_points(), cloud.n_points());
    let (mut e_sum, mut e_lin, mut e_grad, mut e_fd, mut e_field) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    // linear field u = a0 + b·(x − x_c)/L over the cloud's bounding box (center x_c, diagonal L)
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for x in &cloud.node_position {
        for k in 0..3 {
            lo[k] = lo[k].min(x[k]);
            hi[k] = hi[k].max(x[k]);
        }
    }
    let xc: [f64; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
    let big_l = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    let a0 = 0.7;
    let b = [1.3, -0.4, 2.1];
    let field =
        |x: &[f64; 3]| a0 + (b[0] * (x[0] - xc[0]) + b[1] * (x[1] - xc[1]) + b[2] * (x[2] - xc[2])) / big_l;
    for p in 0..cloud.n_points() {
        let rg = sf.range(p);
        let xp = cloud.point_position[p];
        let h = 2.0 * sf.r_p[p];
        let nodes: Vec<[f64; 3]> =
            sf.supports.of(p).iter().map(|&i| cloud.node_position[i as usize]).collect();
        let n = &sf.n[rg.clone()];
        let g = &sf.grad_n[rg.clone()];
        // sorted by global id
        assert!(sf.node_gid[rg.clone()].windows(2).all(|w| w[0] < w[1]), "{name}: support not sorted");
        assert!(n.len() >= 4);
        // partition of unity and 0 ≤ N ≤ 1
        let s: f64 = n.iter().sum();
        e_sum = e_sum.max((s - 1.0).abs());
        assert!(n.iter().all(|&v| (0.0..=1.0).contains(&v)), "{name}: N outside [0, 1] at point {p}");
        // first-order consistency: Σ N x_I = x_p (relative to h_p), Σ ∇N ⊗ x_I = I, Σ ∇N = 0
        for a in 0..3 {
            let xa: f64 = n.iter().zip(&nodes).map(|(ni, x)| ni * x[a]).sum();
            e_lin = e_lin.max((xa - xp[a]).abs() / h);
            let gsum: f64 = g.iter().map(|gi| gi[a]).sum();
            e_grad = e_grad.max(gsum.abs() * h);
            for c in 0..3 {
                let m: f64 = g.iter().zip(&nodes).map(|(gi, x)| gi[c] * (x[a] - xp[a])).sum();
                let want = if a == c { 1.0 } else { 0.0 };
                e_grad = e_grad.max((m - want).abs());
            }
        }
        // a linear field is reproduced exactly, value and gradient
        let up: f64 = n.iter().zip(&nodes).map(|(ni, x)| ni * field(x)).sum();
        e_field = e_field.max((up - field(&xp)).abs());
        for a in 0..3 {
            let ga: f64 = g.iter().zip(&nodes).map(|(gi, x)| gi[a] * field(x)).sum();
            e_field = e_field.max((ga * big_l - b[a]).abs() / 2.1);
        }
        // ∇N against central finite differences of N (support and β fixed, λ re-solved):
        // fourth-order stencil (f(−2δ) − 8f(−δ) + 8f(δ) − f(2δ)) / 12δ, δ = 1e-5 h_p
        let delta = 1e-5 * h;
        let gscale = g.iter().map(|v| v[0].abs().max(v[1].abs()).max(v[2].abs())).fold(0.0, f64::max);
        let mut fd = vec![0.0; n.len()];
        let mut nv = vec![0.0; n.len()];
        let mut scratch = vec![[0.0; 3]; n.len()];
        for a in 0..3 {
            fd.iter_mut().for_each(|v| *v = 0.0);
            for (step, weight) in [(-2.0, 1.0), (-1.0, -8.0), (1.0, 8.0), (2.0, -1.0)] {
                let mut x = xp;
                x[a] += step * delta;
                let mut lam = sf.lambda[p];
                lme_shape_functions(&x, &nodes, sf.beta[p], h, &mut lam, &mut nv, &mut scratch, params)
                    .unwrap();
                for i in 0..n.len() {
                    fd[i] += weight * nv[i] / (12.0 * delta);
                }
            }
            for i in 0..n.len() {
                e_fd = e_fd.max((fd[i] - g[i][a]).abs() / gscale);
            }
        }
    }
    println!(
        "{name}: max |ΣN−1| {e_sum:.1e}, max |ΣN x−x_p|/h {e_lin:.1e}, max |Σ∇N⊗x−I| {e_grad:.1e}, \
         linear field {e_field:.1e}, ∇N vs FD {e_fd:.1e}"
    );
    assert!(e_sum <= 1e-10, "{name}: partition of unity {e_sum}");
    assert!(e_lin <= 1e-10, "{name}: linear consistency {e_lin}");
    assert!(e_grad <= 1e-10, "{name}: gradient consistency {e_grad}");
    assert!(e_field <= 1e-10, "{name}: linear field {e_field}");
    assert!(e_fd <= 1e-6, "{name}: finite differences {e_fd}");
}

fn run(name: &str, bodies: &[Body]) -> (Cloud, ShapeFunctions) {
    let cloud = Cloud::from_bodies(bodies).unwrap();
    let params = ShapeParams::default();
    let t = std::time::Instant::now();
    let sf = cloud.initial_shape_functions(&params).unwrap();
    let dt = t.elapsed().as_secs_f64();
    println!(
        "{name}: {} nodes, {} points, shape functions in {dt:.3} s\n{name}: {}",
        cloud.n_nodes(),
        cloud.n_points(),
        sf.stats()
    );
    check_all_points(name, &cloud, &sf, &params.lme);
    (cloud, sf)
}

#[test]
fn cube_every_point_consistent() {
    let (cloud, sf) = run("cube", &[body("cube", cube_mesh())]);
    // global ids: nodes then points, each in mesh order
    assert_eq!(cloud.node_gid, (0..cloud.n_nodes() as u64).collect::<Vec<_>>());
    let vol: f64 = cloud.point_volume.iter().sum();
    assert!((vol - 1.0).abs() < 1e-12);
    assert!((cloud.point_mass.iter().sum::<f64>() - 7900.0).abs() < 1e-8);
    // β_p h_p² = γ_LME
    for p in 0..sf.n_points() {
        assert!((sf.beta[p] * 4.0 * sf.r_p[p] * sf.r_p[p] - 1.2).abs() < 1e-12);
    }
}

#[test]
fn sphere_every_point_consistent() {
    run("sphere", &[body("sphere", mesh_sphere([0.0; 3], 1.0, 0.35).unwrap())]);
}

#[test]
fn two_particles_on_a_plate_every_point_consistent() {
    let bodies = two_particles_on_a_plate();
    let (cloud, sf) = run("two-particles", &bodies);
    // the search connects the bodies: some supports mix nodes of different bodies
    let mixed = (0..sf.n_points())
        .filter(|&p| {
            let s = sf.supports.of(p);
            s.iter().any(|&i| cloud.node_body[i as usize] != cloud.point_body[p])
        })
        .count();
    println!("two-particles: {mixed} points have nodes of another body in their support");
    assert!(mixed > 0);
    // global ids are concatenated in declaration order
    let n_plate = bodies[0].mesh.n_vertices();
    assert_eq!(cloud.node_body[n_plate - 1], 0);
    assert_eq!(cloud.node_body[n_plate], 1);
    assert!(cloud.point_tet_nodes[0].iter().all(|&g| g < n_plate as u64));
}

#[test]
fn distorted_cloud_recovers() {
    let mesh = mesh_box([0.0; 3], [1.0; 3], 0.2).unwrap();
    let h = mesh.mean_edge_length();
    let distorted = mesh.jittered(0.3 * h, 42);
    let (_, sf) = run("distorted", &[body("distorted", distorted)]);
    let st = sf.stats();
    assert!(st.enlarged_points + st.fallback_points > 0, "distortion should need recoveries: {st}");
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let cloud = Cloud::from_bodies(&[body("cube", cube_mesh().jittered(0.05, 7))]).unwrap();
    let params = ShapeParams::default();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let a = one.install(|| cloud.initial_shape_functions(&params).unwrap());
    let b = two.install(|| cloud.initial_shape_functions(&params).unwrap());
    assert_eq!(a.node_gid, b.node_gid);
    assert!(a.n.iter().zip(&b.n).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.grad_n.iter().zip(&b.grad_n).all(|(x, y)| (0..3).all(|k| x[k].to_bits() == y[k].to_bits())));
}

#[test]
fn warm_start_from_converged_lambda_needs_no_iteration() {
    let cloud = Cloud::from_bodies(&[body("cube", cube_mesh())]).unwrap();
    let params = ShapeParams::default();
    let first = cloud.initial_shape_functions(&params).unwrap();
    let prev = cloud.initial_supports().unwrap();
    let again = compute_shape_functions(
        &cloud.node_position,
        &cloud.node_gid,
        &cloud.point_position,
        &cloud.point_volume,
        &cloud.point_gid,
        &prev,
        Some(&first.lambda),
        &params,
    )
    .unwrap();
    assert_eq!(again.stats().newton_iterations[2], 0);
}

#[test]
fn point_outside_every_hull_is_an_error_not_a_panic() {
    let mut cloud = Cloud::from_bodies(&[body("cube", cube_mesh())]).unwrap();
    cloud.point_position[3] = [2.0, 0.5, 0.5];
    match cloud.initial_shape_functions(&ShapeParams::default()) {
        Err(DiscretizationError::SupportSearch { point_gid, reason }) => {
            assert_eq!(point_gid, 3);
            assert!(reason.contains("all"), "{reason}");
        }
        other => panic!("expected a support-search error, got {:?}", other.map(|s| s.stats())),
    }
    let bad =
        ShapeParams { search: SearchParams { c_enla: 1.0, ..Default::default() }, ..Default::default() };
    let err =
        Cloud::from_bodies(&[body("cube", cube_mesh())]).unwrap().initial_shape_functions(&bad).unwrap_err();
    assert!(err.to_string().contains("c_enla"), "{err}");
    let bad = Body { name: "x".into(), mesh: cube_mesh(), density: -1.0 };
    assert!(matches!(
        Cloud::from_bodies(&[bad]),
        Err(DiscretizationError::InvalidInput { name: "density", .. })
    ));
}

#[test]
fn msh_import_builds_a_cloud() {
    let text = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 5 1 5\n3 1 0 5\n1\n2\n3\n4\n5\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 1 1\n$EndNodes\n$Elements\n1 2 1 2\n3 1 4 2\n1 1 2 3 4\n2 2 3 4 5\n$EndElements\n";
    let mesh = parse_msh4(text).unwrap();
    let cloud = Cloud::from_bodies(&[body("msh", mesh)]).unwrap();
    assert_eq!((cloud.n_nodes(), cloud.n_points()), (5, 2));
    assert!((cloud.point_volume.iter().sum::<f64>() - 0.5).abs() < 1e-15);
    let err = parse_msh4(&text.replace("$EndNodes", "$EndNodez")).unwrap_err();
    assert!(err.to_string().contains("line 17"), "{err}");
}

fn bed_params(seed: u64) -> RainParams {
    RainParams {
        count: 60,
        diameters: DiameterDistribution::TruncatedNormal {
            mean: 30e-6,
            std_dev: 6e-6,
            d_min: 20e-6,
            d_max: 45e-6,
        },
        region_min: [0.0, 0.0],
        region_max: [120e-6, 120e-6],
        substrate_top: 0.0,
        seed,
    }
}

#[test]
fn packing_is_admissible_and_seeded() {
    let bed = rain_deposition(&bed_params(11)).unwrap();
    assert_eq!(bed.particles.len(), 60);
    let h = bed.bed_height();
    let rho = bed.packing_density(h);
    let rho_2d = bed.packing_density(0.5 * h);
    println!(
        "packing: 60 particles, bed height {:.1} µm, density {rho:.3} (up to the bed top), {rho_2d:.3} (up to half the bed height), max overlap {:.2e} m, max substrate penetration {:.2e} m",
        h * 1e6,
        bed.max_overlap(),
        bed.max_substrate_penetration()
    );
    // no overlaps: |c_i − c_j| ≥ r_i + r_j − tiny
    for (i, a) in bed.particles.iter().enumerate() {
        for b in &bed.particles[i + 1..] {
            let d = ((a.center[0] - b.center[0]).powi(2)
                + (a.center[1] - b.center[1]).powi(2)
                + (a.center[2] - b.center[2]).powi(2))
            .sqrt();
            assert!(d >= a.radius + b.radius - 1e-15, "overlap {}", a.radius + b.radius - d);
        }
        assert!(a.center[2] - a.radius >= 0.0, "particle {i} penetrates the substrate");
        assert!((20e-6..=45e-6).contains(&(2.0 * a.radius)));
        assert!(a.center[0] - a.radius >= 0.0 && a.center[0] + a.radius <= 120e-6);
    }
    // several particles rest on others (it is a bed, not a monolayer of drops)
    assert!(bed.particles.iter().filter(|p| p.center[2] - p.radius > 1e-9).count() > 5);
    assert!(rho > 0.2 && rho < 0.64, "density {rho}");
    // same seed → same bed bitwise; different seed → different bed
    let again = rain_deposition(&bed_params(11)).unwrap();
    assert!(bed.particles.iter().zip(&again.particles).all(|(a, b)| {
        a.radius.to_bits() == b.radius.to_bits()
            && (0..3).all(|k| a.center[k].to_bits() == b.center[k].to_bits())
    }));
    let other = rain_deposition(&bed_params(12)).unwrap();
    assert_ne!(bed.particles, other.particles);
}

#[test]
fn packed_particles_mesh_and_discretize() {
    let mut p = bed_params(5);
    p.count = 3;
    let bed = rain_deposition(&p).unwrap();
    let mut bodies =
        vec![body("substrate", mesh_box([0.0, 0.0, -30e-6], [200e-6, 200e-6, 0.0], 25e-6).unwrap())];
    for (i, q) in bed.particles.iter().enumerate() {
        bodies.push(body(&format!("particle-{i}"), mesh_sphere(q.center, q.radius, 0.5 * q.radius).unwrap()));
    }
    run("bed-3", &bodies);
}
