//! Gymnasium 1.4.0 parity: replays every trajectory in fixtures/envs (made by
//! fixtures/envs/make_env_fixtures.py with Gymnasium 1.4.0 + mujoco 3.17.0) and compares
//! observations, rewards and reward components within 1e-8 (absolute or relative) and the
//! terminated flags exactly.
//!
//! The fixtures were made on x86-64, where dembpo links the same `libmujoco.so` as Gymnasium's
//! wheel, so there every step of every trajectory is compared. On another architecture MuJoCo's
//! own build rounds differently, and in the chaotic models the difference grows step by step: on
//! aarch64 (MuJoCo 3.17.0's aarch64 wheel, under qemu) Hopper, Walker2d and InvertedPendulum still
//! agree to 1e-12 after 300 steps, but HalfCheetah, Ant, InvertedDoublePendulum and Humanoid first
//! exceed 1e-8 between steps 30 and 247. There the first [`PORTABLE_STEPS`] steps of each
//! trajectory are compared, where a difference of meaning (a reward term, the observation's
//! layout, a termination rule) shows at once and rounding has not yet grown.

use std::path::{Path, PathBuf};

use dembpo::env::replay::{read_numeric_csv, replay};
use dembpo::env::{ENV_IDS, RewardComponents};

const TOL: f64 = 1e-8;

/// Steps compared per trajectory away from x86-64 (the module notes).
const PORTABLE_STEPS: usize = 20;

/// How many steps of each trajectory this architecture compares.
fn steps_compared(len: usize) -> usize {
    if cfg!(target_arch = "x86_64") {
        len
    } else {
        len.min(PORTABLE_STEPS)
    }
}

fn close(a: f64, b: f64) -> bool {
    let d = (a - b).abs();
    d <= TOL || d <= TOL * b.abs()
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/envs")
}

/// Column index by header name.
fn header(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect()
}

fn component(c: &RewardComponents, key: &str) -> Option<f64> {
    Some(match key {
        "reward_forward" => c.forward,
        "reward_ctrl" => c.ctrl,
        "reward_contact" => c.contact,
        "reward_survive" => c.healthy,
        "x_velocity" => c.x_velocity,
        _ => return None,
    })
}

/// What [`check_trajectory`] found in one fixture trajectory.
struct Checked {
    /// Gymnasium's steps in the fixture (all of them are replayed; the first
    /// [`steps_compared`] are compared).
    steps: usize,
    /// Whether Gymnasium's episode terminated somewhere in it.
    terminated: bool,
}

/// Replays one fixture trajectory and asserts it step by step against Gymnasium's.
fn check_trajectory(env_id: &str, dir: &Path) -> Checked {
    let init = read_numeric_csv(&dir.join("init.csv")).unwrap().remove(0);
    let actions = read_numeric_csv(&dir.join("actions.csv")).unwrap();
    let expected = read_numeric_csv(&dir.join("expected.csv")).unwrap();
    let rows = replay(env_id, &init, &actions).unwrap();
    assert_eq!(
        rows.len(),
        expected.len(),
        "{}: number of steps",
        dir.display()
    );
    let info_path = dir.join("info.csv");
    let info_cols = header(&info_path);
    let info = read_numeric_csv(&info_path).unwrap();
    let mut penalty_cols = Vec::new();
    for (k, name) in info_cols.iter().enumerate() {
        // every reward term Gymnasium reports is compared: a new or renamed one fails here
        // rather than going unchecked
        assert!(
            !name.starts_with("reward_") || component(&RewardComponents::default(), name).is_some(),
            "{}: info.csv's reward term {name} has no counterpart in dembpo's reward components",
            dir.display()
        );
        if name == "distance_penalty" || name == "velocity_penalty" {
            penalty_cols.push(k);
        }
    }
    let compared = steps_compared(rows.len());
    for (i, (got, want)) in rows.iter().zip(&expected).take(compared).enumerate() {
        let ctx = format!("{} step {i}", dir.display());
        assert_eq!(got.step as f64, want[0], "{ctx}: step index");
        assert!(
            close(got.reward, want[1]),
            "{ctx}: reward {} vs Gymnasium {}",
            got.reward,
            want[1]
        );
        assert_eq!(got.terminated, want[2] != 0.0, "{ctx}: terminated");
        assert_eq!(got.truncated, want[3] != 0.0, "{ctx}: truncated");
        assert_eq!(got.obs.len(), want.len() - 4, "{ctx}: observation size");
        for (j, (a, b)) in got.obs.iter().zip(&want[4..]).enumerate() {
            assert!(close(*a, *b), "{ctx}: obs_{j} = {a} vs Gymnasium {b}");
        }
        for (k, name) in info_cols.iter().enumerate().skip(1) {
            if let Some(v) = component(&got.components, name) {
                assert!(
                    close(v, info[i][k]),
                    "{ctx}: {name} = {v} vs Gymnasium {}",
                    info[i][k]
                );
            }
        }
        if !penalty_cols.is_empty() {
            let want_other: f64 = penalty_cols.iter().map(|&k| info[i][k]).sum();
            assert!(close(got.components.other, want_other), "{ctx}: penalties");
        }
    }
    Checked {
        steps: expected.len(),
        terminated: expected.iter().any(|r| r[2] != 0.0),
    }
}

#[test]
fn every_environment_matches_gymnasium() {
    for id in ENV_IDS {
        let env_dir = fixtures().join(id);
        let mut trajs: Vec<PathBuf> = std::fs::read_dir(&env_dir)
            .unwrap_or_else(|e| panic!("{}: {e}", env_dir.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.join("expected.csv").exists())
            .collect();
        trajs.sort();
        assert!(trajs.len() >= 3, "{id}: at least 3 fixture trajectories");
        let mut terminated_somewhere = false;
        for dir in &trajs {
            let checked = check_trajectory(id, dir);
            assert!(
                checked.steps >= 300,
                "{}: at least 300 steps",
                dir.display()
            );
            terminated_somewhere |= checked.terminated;
        }
        if id != "HalfCheetah-v5" {
            assert!(
                terminated_somewhere,
                "{id}: the fixtures include a terminating episode"
            );
        }
    }
}
