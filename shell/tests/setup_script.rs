//! scripts/setup-mujoco.sh on a scratch copy of the repository: idempotent, works offline once the
//! wheels are there, and says what to do when a download is corrupt or impossible.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A scratch "repository" holding only the set-up script and, optionally, the real wheels.
fn scratch(name: &str, with_wheels: bool) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-setup-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("scripts")).unwrap();
    std::fs::copy(
        repo().join("scripts/setup-mujoco.sh"),
        dir.join("scripts/setup-mujoco.sh"),
    )
    .unwrap();
    if with_wheels {
        let wheels = dir.join(".deps/wheels");
        std::fs::create_dir_all(&wheels).unwrap();
        for entry in std::fs::read_dir(repo().join(".deps/wheels")).unwrap() {
            let p = entry.unwrap().path();
            std::fs::copy(&p, wheels.join(p.file_name().unwrap())).unwrap();
        }
    }
    dir
}

/// Runs the script with PyPI unreachable (an index on a closed local port, no pip cache).
fn run_offline(dir: &Path) -> Output {
    Command::new("bash")
        .arg(dir.join("scripts/setup-mujoco.sh"))
        .env("PIP_INDEX_URL", "http://127.0.0.1:9/simple")
        .env("PIP_NO_CACHE_DIR", "1")
        .env("PIP_RETRIES", "0")
        .env("PIP_TIMEOUT", "2")
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn unpacks_offline_from_present_wheels_and_second_run_does_nothing() {
    let dir = scratch("offline", true);
    let o = run_offline(&dir);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join(".deps/mujoco/lib/libmujoco.so.3.17.0").is_file());
    assert_eq!(
        std::fs::read_link(dir.join(".deps/mujoco/lib/libmujoco.so")).unwrap(),
        Path::new("libmujoco.so.3.17.0")
    );
    for xml in [
        "hopper.xml",
        "walker2d_v5.xml",
        "half_cheetah.xml",
        "ant.xml",
        "humanoid.xml",
        "inverted_pendulum.xml",
        "inverted_double_pendulum.xml",
    ] {
        assert!(
            dir.join(".deps/gymnasium/assets").join(xml).is_file(),
            "{xml}"
        );
    }
    let again = run_offline(&dir);
    assert!(again.status.success());
    assert!(
        again.stderr.is_empty() && again.stdout.is_empty(),
        "a second run does nothing: {}",
        stderr(&again)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn corrupt_wheel_is_reported_and_replaced_or_the_download_failure_explained() {
    let dir = scratch("corrupt", true);
    let wheel = std::fs::read_dir(dir.join(".deps/wheels"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("mujoco-")
        })
        .unwrap();
    let mut bytes = std::fs::read(&wheel).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&wheel, bytes).unwrap();
    let o = run_offline(&dir);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("checksum mismatch for") && err.contains("(corrupt download?)"),
        "{err}"
    );
    let last = err.lines().last().unwrap();
    assert!(
        last.starts_with("setup-mujoco: could not download mujoco-3.17.0-")
            && last.ends_with("re-run scripts/setup-mujoco.sh when PyPI is reachable"),
        "{last}"
    );
    assert!(
        !dir.join(".deps/.stamp").exists(),
        "an incomplete set-up is not marked done"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn missing_model_file_is_a_clear_error() {
    let err = dembpo::env::sim::Sim::load("/nonexistent/hopper.xml", 4)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.starts_with(
            "MuJoCo model file /nonexistent/hopper.xml not found: run scripts/setup-mujoco.sh"
        ),
        "{err}"
    );
    dembpo::env::sim::check_mujoco_version().expect("the linked libmujoco is 3.17.0");
}

#[test]
fn an_architecture_without_a_pinned_wheel_is_a_clear_error() {
    let dir = scratch("arch", false);
    let o = Command::new("bash")
        .arg(dir.join("scripts/setup-mujoco.sh"))
        .env("DEMBPO_MUJOCO_ARCH", "riscv64")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        stderr(&o).trim_end(),
        "setup-mujoco: no pinned MuJoCo 3.17.0 wheel for the architecture 'riscv64' (x86_64 and \
         aarch64 have one); set DEMBPO_MUJOCO_ARCH to one of them for a cross build"
    );
    assert!(
        !dir.join(".deps").exists(),
        "nothing is fetched or unpacked"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
