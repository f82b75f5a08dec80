//! DEMBPO's adaptive-split rollout on Hopper-v5 at a fixed horizon of 5: one model round after
//! the warm-up keeps (nearly) MBPO's H transitions per start state, in both directions, with a
//! split that differs between start states (issue: DEMBPO's mechanisms in effect).

mod common;

use common::{column, dembpo_bin, tmp};
use std::process::Command;

#[test]
fn dembpo_keeps_h_transitions_per_start_in_both_directions_at_h5() {
    let dir = tmp("split", "hopper");
    let (starts, h) = (4000.0, 5.0);
    let out = Command::new(dembpo_bin())
        .args(["train", "--algo", "dembpo", "--env", "Hopper-v5"])
        .args(["--steps", "1100", "--seed", "5", "--out"])
        .arg(&dir)
        .args(["--set", "model_based.horizon=[1,1,5,5]"])
        .args(["--set", "train.init_steps=1000"])
        .args(["--set", "model_based.rollout_batch=4000"])
        .args(["--set", "model_based.updates_per_step=1"])
        .args(["--set", "model_based.model_hidden=[64,64]"])
        .args(["--set", "train.eval_episodes=1", "--set", "threads=1"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let model = dir.join("model.csv");
    let one = |name: &str| {
        let c = column(&model, name);
        assert_eq!(c.len(), 1, "one model round: {name} {c:?}");
        c[0].1
    };
    assert_eq!(one("rollout/horizon"), h);
    assert_eq!(one("rollout/starts"), starts);
    let kept = one("rollout/kept");
    assert!(
        kept >= 0.9 * starts * h,
        "kept {kept} of {} (starts × H)",
        starts * h
    );
    let (fwd, bwd) = (one("rollout/forward_count"), one("rollout/backward_count"));
    assert_eq!(fwd + bwd, kept);
    assert!(
        fwd > 0.2 * kept && bwd > 0.2 * kept,
        "forward {fwd}, backward {bwd}"
    );
    // k1 + k2 = 5 for every start: a mean k1 that is not a whole number means the split
    // differs between start states.
    let (k1, k2) = (
        one("rollout/split_forward_mean"),
        one("rollout/split_backward_mean"),
    );
    assert!((k1 + k2 - h).abs() < 1e-9, "k1 {k1} + k2 {k2}");
    assert!(k1.fract() > 0.01 && k1.fract() < 0.99, "mean k1 {k1}");
    // The measured open-loop errors grow along the horizon.
    for d in ["forward", "backward"] {
        let (g, e1, eh) = (
            one(&format!("model/{d}_growth")),
            one(&format!("model/{d}_error_1")),
            one(&format!("model/{d}_error_h")),
        );
        assert!(
            g >= 1.0 && e1 > 0.0 && eh > e1,
            "{d}: growth {g}, E(1) {e1}, E(H) {eh}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
