//! Finds PETSc and MPI (through `cmake-deps/` when cmake is available, else pkg-config), links
//! `petsc_real`, and generates PETSc bindings with bindgen.
//!
//! Environment: `PETSC_DIR`/`PETSC_ARCH` select a non-system PETSc; `MELTPOINT_DEPS_ROUTE=pkg-config`
//! skips cmake.

use std::collections::HashMap;
use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

struct Deps {
    route: &'static str,
    petsc_version: String,
    include_dirs: Vec<String>,
    lib_dirs: Vec<String>,
    libs: Vec<String>,
}

fn split_list(s: &str) -> Vec<String> {
    s.split(';').filter(|x| !x.is_empty()).map(str::to_owned).collect()
}

fn via_cmake(out: &Path) -> Option<Deps> {
    if env::var("MELTPOINT_DEPS_ROUTE").as_deref() == Ok("pkg-config") {
        return None;
    }
    let build = out.join("cmake-deps");
    let status = Command::new("cmake")
        .arg("-S")
        .arg("cmake-deps")
        .arg("-B")
        .arg(&build)
        .arg("-Wno-dev")
        .output()
        .ok()?;
    if !status.status.success() {
        println!(
            "cargo:warning=cmake-deps failed, falling back to pkg-config: {}",
            String::from_utf8_lossy(&status.stderr).lines().last().unwrap_or("")
        );
        return None;
    }
    let text = std::fs::read_to_string(build.join("meltpoint-deps.txt")).ok()?;
    let kv: HashMap<&str, &str> = text.lines().filter_map(|l| l.split_once('=')).collect();
    let mut include_dirs = split_list(kv.get("PETSC_INCLUDE_DIRS")?);
    include_dirs.extend(split_list(kv.get("MPI_INCLUDE_DIRS")?));
    Some(Deps {
        route: "cmake",
        petsc_version: kv.get("PETSC_VERSION")?.to_string(),
        include_dirs,
        lib_dirs: split_list(kv.get("PETSC_LIBRARY_DIRS")?),
        libs: split_list(kv.get("PETSC_LIBRARIES")?),
    })
}

fn pkg_config(args: &[&str]) -> Vec<String> {
    let out = Command::new("pkg-config")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("pkg-config not runnable ({e}); run jobs/setup-debian.sh"));
    if !out.status.success() {
        panic!(
            "pkg-config {} failed: {}; run jobs/setup-debian.sh or set PETSC_DIR/PETSC_ARCH",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    String::from_utf8_lossy(&out.stdout).split_whitespace().map(str::to_owned).collect()
}

fn via_pkg_config() -> Deps {
    if let Ok(dir) = env::var("PETSC_DIR") {
        let arch = env::var("PETSC_ARCH").unwrap_or_default();
        let pc = format!("{dir}/{arch}/lib/pkgconfig:{dir}/lib/pkgconfig");
        let old = env::var("PKG_CONFIG_PATH").unwrap_or_default();
        env::set_var("PKG_CONFIG_PATH", format!("{pc}:{old}"));
    }
    let strip = |v: Vec<String>, p: &str| -> Vec<String> {
        v.into_iter().filter_map(|s| s.strip_prefix(p).map(str::to_owned)).collect()
    };
    let mut include_dirs = strip(pkg_config(&["--cflags-only-I", "PETSc"]), "-I");
    include_dirs.extend(strip(pkg_config(&["--cflags-only-I", "ompi-c"]), "-I"));
    Deps {
        route: "pkg-config",
        petsc_version: pkg_config(&["--modversion", "PETSc"]).join(""),
        include_dirs,
        lib_dirs: strip(pkg_config(&["--libs-only-L", "PETSc"]), "-L"),
        libs: strip(pkg_config(&["--libs-only-l", "PETSc"]), "-l"),
    }
}

fn main() {
    let out = PathBuf::from(env::var("OUT_DIR").expect("OUT_DIR"));
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=cmake-deps/CMakeLists.txt");
    println!("cargo:rerun-if-changed=src/petsc/wrapper.h");
    for v in ["PETSC_DIR", "PETSC_ARCH", "HDF5_DIR", "MELTPOINT_DEPS_ROUTE"] {
        println!("cargo:rerun-if-env-changed={v}");
    }
    let deps = via_cmake(&out).unwrap_or_else(via_pkg_config);
    println!(
        "cargo:warning=meltpoint: PETSc {} found via {} ({})",
        deps.petsc_version,
        deps.route,
        deps.lib_dirs.join(":")
    );

    for d in &deps.lib_dirs {
        println!("cargo:rustc-link-search=native={d}");
        // The binary must find libpetsc at run time without LD_LIBRARY_PATH.
        println!("cargo:rustc-link-arg=-Wl,-rpath,{d}");
    }
    for l in &deps.libs {
        println!("cargo:rustc-link-lib=dylib={l}");
    }
    println!("cargo:rustc-env=MELTPOINT_PETSC_VERSION_BUILT={}", deps.petsc_version);
    println!("cargo:rustc-env=MELTPOINT_DEPS_ROUTE={}", deps.route);
    // Rebuild the version string when the checked-out commit changes.
    for f in [".git/HEAD", ".git/index"] {
        if Path::new(f).exists() {
            println!("cargo:rerun-if-changed={f}");
        }
    }
    let git = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=MELTPOINT_GIT_HASH={git}");

    let mut b = bindgen::Builder::default()
        .header("src/petsc/wrapper.h")
        .allowlist_function("(Petsc|KSP|PC|Mat|Vec|SNES|IS)[A-Za-z0-9_]*")
        .allowlist_type("(Petsc|KSP|PC|Mat|Vec|SNES|IS|_p_)[A-Za-z0-9_]*")
        .allowlist_var("(PETSC|KSP|PC|MAT|SNES|VEC|INSERT|ADD)_[A-Za-z0-9_]*")
        .allowlist_var("PETSC_COMM_WORLD")
        // MPI types come from rsmpi so that communicators pass straight through.
        .blocklist_type("MPI_.*")
        .blocklist_type("ompi_.*")
        .raw_line("#[allow(unused_imports)] use mpi::ffi::{MPI_Comm, MPI_Datatype, MPI_Op, MPI_Group, MPI_Request, MPI_Status, MPI_Info, MPI_Win, MPI_File, MPI_Errhandler, MPI_Message, MPI_Offset};")
        .default_enum_style(bindgen::EnumVariation::Consts)
        .layout_tests(false)
        .generate_comments(false)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()));
    for d in &deps.include_dirs {
        b = b.clang_arg(format!("-I{d}"));
    }
    let bindings = b.generate().expect("bindgen over petscksp.h/petscsnes.h failed");
    bindings.write_to_file(out.join("petsc_bindings.rs")).expect("write PETSc bindings");
}
