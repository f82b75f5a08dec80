// Emits an absolute rpath to the folder holding libmujoco.so (MUJOCO_DYNAMIC_LINK_DIR, set in
// .cargo/config.toml), so binaries, tests and benches all run without LD_LIBRARY_PATH.
// A `$ORIGIN` runpath would only serve target/<profile>/dembpo, not target/<profile>/deps/*.
// It also records the commit it builds (DEMBPO_GIT_COMMIT, for `--version` and each run's
// provenance.csv).
use std::path::Path;
use std::process::Command;

/// `git ARGS` in this crate's folder, trimmed, when git runs and succeeds.
fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// The short commit, `-dirty` when tracked files differ from it, or `unknown` outside git. The
/// build script runs again when HEAD, the branch it names or the index moves, and when a source
/// file of the workspace changes (which may make the tree dirty or clean).
fn commit() -> String {
    for dir in ["src", "../core/src", "../Cargo.lock"] {
        println!("cargo:rerun-if-changed={dir}");
    }
    let Some(hash) = git(&["rev-parse", "--short=12", "HEAD"]) else {
        return "unknown".into();
    };
    // only files that exist: cargo runs the script on every build for a missing one
    let watch = |path: String| {
        if Path::new(&path).exists() {
            println!("cargo:rerun-if-changed={path}");
        }
    };
    if let Some(git_dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        watch(format!("{git_dir}/HEAD"));
        watch(format!("{git_dir}/index"));
    }
    if let (Some(common), Some(branch)) = (
        git(&["rev-parse", "--path-format=absolute", "--git-common-dir"]),
        git(&["symbolic-ref", "-q", "HEAD"]),
    ) {
        watch(format!("{common}/{branch}"));
        watch(format!("{common}/packed-refs"));
    }
    // without the index refresh `git status` may write, which would make the next build run
    // this script again
    let dirty = git(&[
        "--no-optional-locks",
        "status",
        "--porcelain",
        "--untracked-files=no",
    ])
    .is_some_and(|s| !s.is_empty());
    if dirty { format!("{hash}-dirty") } else { hash }
}

fn main() {
    println!("cargo:rustc-env=DEMBPO_GIT_COMMIT={}", commit());
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo:rerun-if-env-changed=DEMBPO_ASSETS_DIR");
    let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") else {
        println!(
            "cargo:warning=MUJOCO_DYNAMIC_LINK_DIR is not set; run scripts/setup-mujoco.sh and build from the repository"
        );
        return;
    };
    if !Path::new(&dir).join("libmujoco.so").exists() {
        panic!(
            "libmujoco.so not found in {dir}: run scripts/setup-mujoco.sh (it fetches MuJoCo 3.17.0 from PyPI)"
        );
    }
    println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    if let Ok(assets) = std::env::var("DEMBPO_ASSETS_DIR") {
        println!("cargo:rustc-env=DEMBPO_BUILD_ASSETS_DIR={assets}");
    }
}
