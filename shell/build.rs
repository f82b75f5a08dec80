// Emits an absolute rpath to the folder holding libmujoco.so (MUJOCO_DYNAMIC_LINK_DIR, set in
// .cargo/config.toml), so binaries, tests and benches all run without LD_LIBRARY_PATH.
// A `$ORIGIN` runpath would only serve target/<profile>/dembpo, not target/<profile>/deps/*.
use std::path::Path;

fn main() {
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
