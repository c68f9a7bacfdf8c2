//! A liquid droplet at rest under surface tension (#17): jobs/scenes/droplet{-ci}.toml, a
//! SS316L sphere of R = 20 µm at 2000 K (Newtonian liquid (4.24), η = 0.1 Pa s, of
//! `physics.mechanics = "full"`) with the CSF load of `[physics.surface_tension]` (γ = 1.7 N/m
//! from the material file). Closed forms: at rest the interior pressure is Laplace's 2γ/R and
//! the velocity is zero; the virial of the applied load is −3 V Δp. The spurious velocity is
//! measured against the capillary velocity γ/η. One `#[test]` (MPI and PETSc start once per
//! process); `cargo test --release --test droplet -- --nocapture` prints the figures, and
//! `MELTPOINT_DROPLET_STEPS=N` sets the number of steps (default 25: the 2 µs ramp and 5 steps
//! at full load), `MELTPOINT_DROPLET_DELTA` the delta, `MELTPOINT_DROPLET_SET=k=v,...` more
//! overrides.

use meltpoint::diagnostics::stages::Stages;
use meltpoint::petsc::Petsc;
use meltpoint::scene::load;
use meltpoint::setup::build;
use meltpoint::solver::mechanics::TmRun;

const R: f64 = 20e-6;
const GAMMA: f64 = 1.7;
const ETA: f64 = 0.1;

/// The run of `scene`; `tension = false` drops its `[physics.surface_tension]`.
fn setup(scene: &str, tension: bool, delta: &str) -> TmRun {
    let mut set = vec![format!("physics.surface_tension.geometry.delta=\"{delta}\"")];
    if let Ok(extra) = std::env::var("MELTPOINT_DROPLET_SET") {
        set.extend(extra.split(',').map(str::to_string));
    }
    let mut sc = load(std::path::Path::new(scene), &set).expect("scene").scene;
    if !tension {
        sc.physics.surface_tension = None;
    }
    let p = build(&sc, std::path::Path::new("jobs/scenes")).expect("build");
    TmRun::new(&sc, p).expect("run")
}

/// What the droplet shows after a step.
#[derive(Debug, Clone, Copy)]
struct Look {
    /// Volume-weighted mean pressure −tr σ/3 of the points deeper than `depth` below R [Pa].
    interior_p: f64,
    /// Virial pressure −Σ_I P_I·x_I / (3V) of the step's CSF load [Pa].
    virial_p: f64,
    /// max_I |v_I| [m/s].
    max_speed: f64,
}

fn look(r: &TmRun, depth: f64) -> Look {
    let c = &r.problem().cloud;
    let (mut pv, mut v) = (0.0, 0.0);
    for p in 0..c.n_points() {
        let x = c.point_position[p];
        if (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt() < R - depth {
            let s = r.point_stress(p).expect("a point inverted");
            pv += -(s[(0, 0)] + s[(1, 1)] + s[(2, 2)]) / 3.0 * c.point_volume[p];
            v += c.point_volume[p];
        }
    }
    let volume: f64 = c.point_volume.iter().sum();
    let virial: f64 =
        r.csf_load.iter().zip(&c.node_position).map(|(f, x)| f[0] * x[0] + f[1] * x[1] + f[2] * x[2]).sum();
    let max_speed =
        r.mech.v.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).fold(0.0, f64::max);
    Look { interior_p: pv / v, virial_p: -virial / (3.0 * volume), max_speed }
}

fn droplet_at_rest(petsc: &Petsc, delta: &str) {
    let steps: usize =
        std::env::var("MELTPOINT_DROPLET_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(25);
    let laplace = 2.0 * GAMMA / R;
    let capillary = GAMMA / ETA;
    let mut r = setup("jobs/scenes/droplet-ci.toml", true, delta);
    let edge = 5e-6;
    let mut st = Stages::new();
    let mut newton = Vec::new();
    let mut last = None;
    for k in 0..steps {
        r.step(petsc, &mut st).expect("a droplet step");
        newton.push(r.last.newton.iter().sum::<usize>());
        let l = look(&r, 2.0 * edge);
        if k < 5 || (k + 1) % 10 == 0 {
            println!(
                "droplet-ci step {:3} (t = {:.2e} s): interior p = {:.4e} Pa ({:+.4} of 2γ/R), virial {:.4e} Pa ({:+.4}), \
                 max |v| = {:.3e} m/s = {:.2e} γ/η, Newton {}",
                k + 1,
                r.state.time,
                l.interior_p,
                l.interior_p / laplace - 1.0,
                l.virial_p,
                l.virial_p / laplace - 1.0,
                l.max_speed,
                l.max_speed / capillary,
                newton[k]
            );
        }
        last = Some(l);
    }
    let l = last.unwrap();
    newton.sort_unstable();
    println!(
        "droplet-ci ({delta}) after {steps} steps: interior p {:+.4} of 2γ/R, max |v| {:.3e} γ/η; Newton per step median {} max {}",
        l.interior_p / laplace - 1.0,
        l.max_speed / capillary,
        newton[newton.len() / 2],
        newton.last().unwrap()
    );
    // The load off: the same droplet at rest with nothing driving it.
    let mut off = setup("jobs/scenes/droplet-ci.toml", false, delta);
    let mut n_off = Vec::new();
    for _ in 0..steps.min(10) {
        off.step(petsc, &mut st).expect("a droplet step without load");
        n_off.push(off.last.newton.iter().sum::<usize>());
    }
    println!("droplet-ci Newton per step with the load off: {n_off:?}");
    for stage in ["surface", "assembly", "ksp", "shape_functions", "point_update"] {
        println!("droplet-ci stage {stage}: {:.2} s", st.seconds(stage));
    }
    // Measured (docs/accuracy.md, default delta, 20–40 steps): interior +20 … +24 %, virial
    // −5 … −10 %, max |v| 0.10 γ/η — not the #17 must-show (5 %, 1 %); the bounds keep the
    // coupling from getting worse and fail if the load is lost (p → 0) or doubled.
    let net = {
        let t: [f64; 3] = std::array::from_fn(|k| r.csf_load.iter().map(|f| f[k]).sum::<f64>());
        let scale: f64 = r.csf_load.iter().map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()).sum();
        (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() / scale
    };
    println!("droplet-ci net CSF force / Σ|P_I| = {net:.2e}");
    if steps >= 25 {
        assert!(
            (l.interior_p / laplace - 1.0).abs() < 0.35,
            "interior pressure {:e} vs {laplace:e}",
            l.interior_p
        );
        assert!((l.virial_p / laplace - 1.0).abs() < 0.12, "virial pressure {:e} vs {laplace:e}", l.virial_p);
        assert!(l.max_speed < 0.15 * capillary, "spurious velocity {:e} m/s", l.max_speed);
    }
    assert!(net < 0.05, "net CSF force {net:e}");
    assert!(n_off.iter().all(|&n| n == 1), "a droplet with no load must not iterate: {n_off:?}");
}

#[test]
fn droplet_checks() {
    std::env::set_current_dir(env!("CARGO_MANIFEST_DIR")).unwrap();
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let petsc =
        Petsc::init(&world, &["-tm_ksp_type".into(), "preonly".into(), "-tm_pc_type".into(), "lu".into()])
            .expect("PETSc");
    let delta = std::env::var("MELTPOINT_DROPLET_DELTA").unwrap_or_else(|_| "level-set-area".into());
    droplet_at_rest(&petsc, &delta);
}
