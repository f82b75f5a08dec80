//! Rollout selection on synthetic models with known error growth.
#![allow(clippy::needless_range_loop)]

use dembpo_core::Direction;
use dembpo_core::rollout::{
    AlwaysValid, BatchModel, PathState, RolloutBuffers, RolloutError, RolloutMode, StepOut,
    Transition, Verdict, run,
};
use rand_core::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// S = 1, A = 1: forward s' = s + 1, backward s = s' − 1; reward +1 / −1; the one-step error
/// is `err(dir, state)`.
struct Line<F: FnMut(Direction, f32) -> f32> {
    err: F,
    batches: Vec<(Direction, usize)>,
}

impl<F: FnMut(Direction, f32) -> f32> BatchModel for Line<F> {
    type Error = ();
    fn state_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn step_batch(
        &mut self,
        dir: Direction,
        states: &[f32],
        with_error: bool,
        _rng: &mut dyn RngCore,
        out: StepOut<'_>,
    ) -> Result<(), ()> {
        self.batches.push((dir, states.len()));
        for (k, &s) in states.iter().enumerate() {
            let d = if dir == Direction::Forward { 1.0 } else { -1.0 };
            out.states[k] = s + d;
            out.actions[k] = d * 0.5;
            out.rewards[k] = d;
            if with_error {
                out.errors[k] = (self.err)(dir, s);
            }
        }
        Ok(())
    }
}

#[derive(Default)]
struct Collect {
    kept: Vec<(usize, Direction, u32, f32, f32, bool)>,
}

impl Collect {
    fn sink(&mut self) -> impl FnMut(&Transition<'_>) + '_ {
        |t: &Transition<'_>| {
            self.kept.push((
                t.path,
                t.direction,
                t.step,
                t.state[0],
                t.next_state[0],
                t.done,
            ))
        }
    }
    fn dirs_of(&self, path: usize) -> Vec<Direction> {
        self.kept
            .iter()
            .filter(|t| t.0 == path)
            .map(|t| t.1)
            .collect()
    }
}

fn run_line<F: FnMut(Direction, f32) -> f32>(
    mode: RolloutMode,
    n: usize,
    model: &mut Line<F>,
    validity: &mut impl dembpo_core::rollout::Validity,
    seed: u64,
) -> (Collect, Vec<PathState>) {
    let mut paths = vec![PathState::new(mode, &mut Xoshiro256PlusPlus::seed_from_u64(0)); n];
    let mut floats = vec![0f32; RolloutBuffers::f32_len(n, 1, 1)];
    let mut index = vec![0u32; RolloutBuffers::index_len(n)];
    let mut buf = RolloutBuffers::new::<()>(1, 1, &mut paths, &mut floats, &mut index).unwrap();
    let starts = vec![0f32; n];
    let mut c = Collect::default();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    run(
        mode,
        model,
        validity,
        &mut c.sink(),
        &mut rng,
        &starts,
        &starts,
        &mut buf,
    )
    .unwrap();
    let paths = buf.paths().to_vec();
    (c, paths)
}

#[test]
fn forward_mode_chains_h_steps() {
    let mut m = Line {
        err: |_, _| 0.0,
        batches: vec![],
    };
    let (c, _) = run_line(
        RolloutMode::Forward { horizon: 4 },
        3,
        &mut m,
        &mut AlwaysValid,
        1,
    );
    assert_eq!(c.kept.len(), 12);
    for p in 0..3 {
        let steps: Vec<_> = c.kept.iter().filter(|t| t.0 == p).collect();
        for (k, t) in steps.iter().enumerate() {
            assert_eq!(
                (t.1, t.2, t.3, t.4, t.5),
                (
                    Direction::Forward,
                    k as u32,
                    k as f32,
                    k as f32 + 1.0,
                    false
                )
            );
        }
    }
    // One batched call per round over all open paths.
    assert_eq!(m.batches, vec![(Direction::Forward, 3); 4]);
}

#[test]
fn bidirectional_keeps_both_and_backward_tuples_are_ordinary() {
    let mut m = Line {
        err: |_, _| 0.0,
        batches: vec![],
    };
    let mode = RolloutMode::Bidirectional {
        forward: 3,
        backward: 2,
    };
    let (c, _) = run_line(mode, 2, &mut m, &mut AlwaysValid, 1);
    let back: Vec<_> = c
        .kept
        .iter()
        .filter(|t| t.0 == 0 && t.1 == Direction::Backward)
        .collect();
    // (s, s') = (−1, 0) then (−2, −1).
    assert_eq!(
        back.iter().map(|t| (t.3, t.4)).collect::<Vec<_>>(),
        vec![(-1.0, 0.0), (-2.0, -1.0)]
    );
    assert_eq!(c.kept.len(), 2 * 5);
}

#[test]
fn adaptive_length_keeps_min_k1_k2_with_the_right_distribution() {
    // H = 6: k1 ∈ 1..=5 uniformly, k2 = 6 − k1 → (fwd 1), (fwd 2), (tie 3), (bwd 2), (bwd 1):
    // length 1 w.p. 2/5, 2 w.p. 2/5, 3 w.p. 1/5; forward half of the time.
    let n = 20_000;
    let mut m = Line {
        err: |_, _| 0.0,
        batches: vec![],
    };
    let (c, paths) = run_line(
        RolloutMode::AdaptiveLength { horizon: 6 },
        n,
        &mut m,
        &mut AlwaysValid,
        7,
    );
    let mut len_counts = [0usize; 7];
    let mut fwd = 0usize;
    for (p, st) in paths.iter().enumerate() {
        let (f, b) = (st.kept(Direction::Forward), st.kept(Direction::Backward));
        assert!(f == 0 || b == 0, "only one direction is kept");
        let len = (f + b) as usize;
        assert!((1..=3).contains(&len));
        len_counts[len] += 1;
        fwd += usize::from(f > 0);
        assert_eq!(c.dirs_of(p).len(), len);
    }
    let frac = |k: usize| len_counts[k] as f64 / n as f64;
    // 5 sigma of a binomial proportion at n = 20 000 is < 0.018.
    assert!((frac(1) - 0.4).abs() < 0.018, "{len_counts:?}");
    assert!((frac(2) - 0.4).abs() < 0.018, "{len_counts:?}");
    assert!((frac(3) - 0.2).abs() < 0.018, "{len_counts:?}");
    assert!((fwd as f64 / n as f64 - 0.5).abs() < 0.018, "{fwd}");
    // H = 2: k1 = 1, k2 = 1 → one step in a random direction; H = 1 likewise.
    for h in [1, 2] {
        let (_, paths) = run_line(
            RolloutMode::AdaptiveLength { horizon: h },
            2000,
            &mut m,
            &mut AlwaysValid,
            9,
        );
        let f = paths
            .iter()
            .filter(|p| p.kept(Direction::Forward) == 1)
            .count();
        assert!(
            paths
                .iter()
                .all(|p| p.kept(Direction::Forward) + p.kept(Direction::Backward) == 1)
        );
        assert!((800..1200).contains(&f), "{f}");
    }
}

#[test]
fn adaptive_error_extends_the_lower_error_direction_and_stops_at_epsilon() {
    use Direction::{Backward as B, Forward as F};
    // Constant one-step errors: forward 0.1, backward 0.27. Accumulated-with-candidate
    // comparisons: 0.1<0.27 F, 0.2<0.27 F, 0.3>0.27 B, 0.3<0.54 F, 0.4 F, 0.5 F, 0.6>0.54 B,
    // 0.6<0.81 F, 0.7 F; then 0.8 > ε = 0.75 closes forward and 0.81 > ε closes backward.
    let mut m = Line {
        err: |d, _| if d == F { 0.1 } else { 0.27 },
        batches: vec![],
    };
    let mode = RolloutMode::AdaptiveError {
        horizon: 100,
        epsilon: 0.75,
    };
    let (c, paths) = run_line(mode, 1, &mut m, &mut AlwaysValid, 3);
    assert_eq!(c.dirs_of(0), vec![F, F, B, F, F, F, B, F, F]);
    assert!((paths[0].accumulated_error(F) - 0.7).abs() < 1e-5);
    assert!((paths[0].accumulated_error(B) - 0.54).abs() < 1e-5);
    // The frontier advances only for the kept direction: forward steps chain 0→1→…→7.
    let fw: Vec<_> = c.kept.iter().filter(|t| t.1 == F).map(|t| t.4).collect();
    assert_eq!(fw, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    // The total budget H also stops it.
    let mode = RolloutMode::AdaptiveError {
        horizon: 4,
        epsilon: 0.75,
    };
    let (c, _) = run_line(mode, 1, &mut m, &mut AlwaysValid, 3);
    assert_eq!(c.dirs_of(0), vec![F, F, B, F]);
}

#[test]
fn adaptive_error_with_growing_error() {
    use Direction::{Backward as B, Forward as F};
    // Forward error grows with distance from the start (0.1·(|s| + 1)), backward is flat 0.25:
    // F (0.1) , F (0.1+0.2=0.3 > 0.25 → B wins at 0.25)… checked against the rule step by step.
    let mut m = Line {
        err: |d, s: f32| if d == F { 0.1 * (s.abs() + 1.0) } else { 0.25 },
        batches: vec![],
    };
    let mode = RolloutMode::AdaptiveError {
        horizon: 100,
        epsilon: 1.0,
    };
    let (c, _) = run_line(mode, 1, &mut m, &mut AlwaysValid, 3);
    // acc_f candidates: 0.1, 0.3, 0.6, 1.0, 1.5; acc_b candidates: 0.25, 0.5, 0.75, 1.0, 1.25.
    // F0.1<B.25 → F; F.3>B.25 → B; F.3<B.5 → F; F.6>B.5 → B; F.6<B.75 → F; F1.0>B.75 → B;
    // F1.0 vs B1.0 (both ≤ ε): whichever wins, the loser's unchanged candidate 1.0 still fits
    // in ε and it keeps the next step, while the winner's next candidate (1.5 / 1.25) exceeds ε
    // and closes it; then the other closes too. So 8 steps, the last two one of each.
    let dirs = c.dirs_of(0);
    assert_eq!(&dirs[..6], &[F, B, F, B, F, B]);
    assert_eq!(dirs.len(), 8);
    assert_ne!(dirs[6], dirs[7]);
}

#[test]
fn validity_failures_stop_a_path() {
    // Backward: predecessors below −2 are invalid (dropped); forward: s' ≥ 3 is terminal (kept
    // with done = true).
    let mut valid = |d: Direction, _: &[f32], _: &[f32], p: &[f32]| match d {
        Direction::Backward if p[0] < -2.0 => Verdict::Invalid,
        Direction::Forward if p[0] >= 3.0 => Verdict::Terminal,
        _ => Verdict::Continue,
    };
    let mut m = Line {
        err: |_, _| 0.0,
        batches: vec![],
    };
    let mode = RolloutMode::Bidirectional {
        forward: 10,
        backward: 10,
    };
    let (c, paths) = run_line(mode, 2, &mut m, &mut valid, 1);
    for p in 0..2 {
        let f: Vec<_> = c
            .kept
            .iter()
            .filter(|t| t.0 == p && t.1 == Direction::Forward)
            .collect();
        let b: Vec<_> = c
            .kept
            .iter()
            .filter(|t| t.0 == p && t.1 == Direction::Backward)
            .collect();
        assert_eq!(
            f.iter().map(|t| (t.4, t.5)).collect::<Vec<_>>(),
            vec![(1.0, false), (2.0, false), (3.0, true)]
        );
        assert_eq!(b.iter().map(|t| t.3).collect::<Vec<_>>(), vec![-1.0, -2.0]);
        assert!(paths[p].is_finished());
    }
    // Batches shrink as paths close: 3 forward rounds, 3 backward rounds (the 3rd is dropped).
    let fw: Vec<_> = m
        .batches
        .iter()
        .filter(|b| b.0 == Direction::Forward)
        .collect();
    assert_eq!(fw.len(), 3);
    // Adaptive-error: an invalid backward prediction closes the backward direction.
    let mode = RolloutMode::AdaptiveError {
        horizon: 20,
        epsilon: 100.0,
    };
    let mut m = Line {
        err: |d, _| if d == Direction::Forward { 1.0 } else { 0.1 },
        batches: vec![],
    };
    let (c, _) = run_line(mode, 1, &mut m, &mut valid, 1);
    let dirs = c.dirs_of(0);
    assert_eq!(
        dirs.iter().filter(|&&d| d == Direction::Backward).count(),
        2
    );
    assert_eq!(dirs.iter().filter(|&&d| d == Direction::Forward).count(), 3);
}

#[test]
fn buffer_and_shape_errors() {
    let mode = RolloutMode::Forward { horizon: 2 };
    let mut paths = vec![PathState::new(mode, &mut Xoshiro256PlusPlus::seed_from_u64(0)); 2];
    let mut floats = vec![0f32; 3];
    let mut index = vec![0u32; 4];
    assert!(matches!(
        RolloutBuffers::new::<()>(1, 1, &mut paths, &mut floats, &mut index),
        Err(RolloutError::BufferSize)
    ));
    let mut floats = vec![0f32; RolloutBuffers::f32_len(2, 1, 1)];
    let mut buf = RolloutBuffers::new::<()>(1, 1, &mut paths, &mut floats, &mut index).unwrap();
    let mut m = Line {
        err: |_, _| 0.0,
        batches: vec![],
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let mut sink = |_: &Transition<'_>| {};
    // Wrong start length; backward start may be empty in forward mode.
    assert_eq!(
        run(
            mode,
            &mut m,
            &mut AlwaysValid,
            &mut sink,
            &mut rng,
            &[0.0],
            &[],
            &mut buf
        ),
        Err(RolloutError::BufferSize)
    );
    assert!(
        run(
            mode,
            &mut m,
            &mut AlwaysValid,
            &mut sink,
            &mut rng,
            &[0.0, 0.0],
            &[],
            &mut buf
        )
        .is_ok()
    );
    let bad = RolloutMode::AdaptiveError {
        horizon: 2,
        epsilon: f32::NAN,
    };
    assert_eq!(
        run(
            bad,
            &mut m,
            &mut AlwaysValid,
            &mut sink,
            &mut rng,
            &[0.0, 0.0],
            &[0.0, 0.0],
            &mut buf
        ),
        Err(RolloutError::InvalidEpsilon)
    );
}

#[test]
fn core_rollout_model_drives_all_modes() {
    use dembpo_core::activation::Activation::{Identity, Relu, Silu};
    use dembpo_core::rollout::CoreRolloutModel;
    use dembpo_core::weights::*;
    use dembpo_core::{Ensemble, ReversePolicy, TanhGaussianActor};
    // S = 2, A = 1, T = 3; weights are small deterministic patterns.
    let pat = |n: usize, k: f32| -> Vec<f32> {
        (0..n)
            .map(|i| ((i * 37 % 17) as f32 / 17.0 - 0.5) * k)
            .collect()
    };
    let (w0, b0, w1, b1) = (pat(3 * 8, 0.5), pat(8, 0.1), pat(8 * 6, 0.3), pat(6, 0.1));
    let layers = [
        DenseRef {
            weight: &w0,
            bias: &b0,
            activation: Silu,
        },
        DenseRef {
            weight: &w1,
            bias: &b1,
            activation: Identity,
        },
    ];
    let (hi, lo) = ([0.5f32; 3], [-10.0f32; 3]);
    let member = MemberRef {
        layers: &layers,
        max_logvar: &hi,
        min_logvar: &lo,
    };
    let members = [member, member, member];
    let ens = |direction| {
        let net = NetworkRef::Ensemble(EnsembleRef {
            state_dim: 2,
            action_dim: 1,
            direction,
            input_mean: &[0.0; 3],
            input_std: &[1.0; 3],
            target_mean: &[0.0; 3],
            target_std: &[0.1; 3],
            elites: &[0, 2],
            members: &members,
        });
        let mut b = vec![0u8; encoded_len(&net).unwrap()];
        encode_into(&net, &mut b).unwrap();
        b
    };
    let (pw0, pb0, pw1, pb1) = (pat(2 * 8, 0.5), pat(8, 0.1), pat(8 * 2, 0.3), pat(2, 0.1));
    let players = [
        DenseRef {
            weight: &pw0,
            bias: &pb0,
            activation: Relu,
        },
        DenseRef {
            weight: &pw1,
            bias: &pb1,
            activation: Identity,
        },
    ];
    let actor_net = NetworkRef::Actor(ActorRef {
        input_mean: &[0.0; 2],
        input_std: &[1.0; 2],
        action_scale: &[1.0],
        action_offset: &[0.0],
        layers: &players,
    });
    let rev_net = NetworkRef::Reverse(ReverseRef {
        input_mean: &[0.0; 2],
        input_std: &[1.0; 2],
        layers: &players,
        max_logvar: &[1.0],
        min_logvar: &[-10.0],
    });
    let enc = |n: &NetworkRef<'_>| {
        let mut b = vec![0u8; encoded_len(n).unwrap()];
        encode_into(n, &mut b).unwrap();
        b
    };
    let (fb, bb, ab, rb) = (
        ens(Direction::Forward),
        ens(Direction::Backward),
        enc(&actor_net),
        enc(&rev_net),
    );
    let mut fwd = Ensemble::<2, 8, 3>::from_blob(&fb).unwrap();
    let mut bwd = Ensemble::<2, 8, 3>::from_blob(&bb).unwrap();
    let mut actor = TanhGaussianActor::<2, 8>::from_blob(&ab).unwrap();
    let mut rev = ReversePolicy::<2, 8>::from_blob(&rb).unwrap();
    let mut model = CoreRolloutModel {
        forward: Some((&mut fwd, &mut actor)),
        backward: Some((&mut bwd, &mut rev)),
    };
    let n = 4;
    for mode in [
        RolloutMode::Forward { horizon: 3 },
        RolloutMode::Bidirectional {
            forward: 2,
            backward: 2,
        },
        RolloutMode::AdaptiveLength { horizon: 5 },
        RolloutMode::AdaptiveSplit {
            horizon: 4,
            growth: [1.3, 1.1],
        },
        RolloutMode::AdaptiveError {
            horizon: 6,
            epsilon: 10.0,
        },
    ] {
        let mut paths = vec![PathState::new(mode, &mut Xoshiro256PlusPlus::seed_from_u64(0)); n];
        let mut floats = vec![0f32; RolloutBuffers::f32_len(n, 2, 1)];
        let mut index = vec![0u32; RolloutBuffers::index_len(n)];
        let mut buf = RolloutBuffers::new::<()>(2, 1, &mut paths, &mut floats, &mut index).unwrap();
        let starts = vec![0.1f32; 2 * n];
        let mut kept = 0usize;
        let mut sink = |t: &Transition<'_>| {
            assert!(t.state.iter().chain(t.next_state).all(|x| x.is_finite()));
            assert!((-1.0..=1.0).contains(&t.action[0]));
            kept += 1;
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let stats = run(
            mode,
            &mut model,
            &mut AlwaysValid,
            &mut sink,
            &mut rng,
            &starts,
            &starts,
            &mut buf,
        )
        .unwrap();
        assert_eq!(stats.kept[0] + stats.kept[1], kept as u64);
        let n32 = n as u32;
        let want = match mode {
            RolloutMode::Forward { .. } => n32 * 3..=n32 * 3,
            RolloutMode::Bidirectional { .. } => n32 * 4..=n32 * 4,
            // H = 5: min(k1, 5 − k1) ∈ {1, 2}.
            RolloutMode::AdaptiveLength { .. } => n32..=n32 * 2,
            RolloutMode::AdaptiveSplit { .. } => n32 * 4..=n32 * 4,
            // ε = 10 is never reached by these small networks: the budget H = 6 stops each path.
            RolloutMode::AdaptiveError { .. } => n32 * 6..=n32 * 6,
        };
        assert!(want.contains(&(kept as u32)), "{mode:?}: {kept}");
    }
}

#[test]
fn adaptive_split_keeps_h_per_start_with_a_split_that_follows_each_state_s_errors() {
    // Forward disagreement 0.1 everywhere; backward rises from 0.02 to 0.18 over the start
    // states (rows come in path order), so the split moves from backward to forward.
    let n = 64;
    let mut row = [0usize; 2];
    let mut m = Line {
        err: move |dir: Direction, _| {
            let d = dir.index();
            let i = row[d] % n;
            row[d] += 1;
            if dir == Direction::Forward {
                0.1
            } else {
                0.02 + 0.16 * i as f32 / (n - 1) as f32
            }
        },
        batches: vec![],
    };
    let h = 5;
    let mode = RolloutMode::AdaptiveSplit {
        horizon: h,
        growth: [1.5, 1.5],
    };
    let (c, paths) = run_line(mode, n, &mut m, &mut AlwaysValid, 4);
    assert_eq!(c.kept.len(), n * h as usize, "every start keeps H");
    let k1: Vec<u32> = paths.iter().map(|p| p.split(Direction::Forward)).collect();
    assert!(k1.windows(2).all(|w| w[0] <= w[1]), "{k1:?}");
    // 0.02·1.5^3 = 0.0675 < 0.1 < 0.02·1.5^4: [1, 4] at the low end; at 0.18: [3, 2].
    assert_eq!((k1[0], k1[n - 1]), (1, 3), "{k1:?}");
    for (p, st) in paths.iter().enumerate() {
        assert_eq!(st.kept(Direction::Forward), k1[p]);
        assert_eq!(
            st.kept(Direction::Forward) + st.kept(Direction::Backward),
            h
        );
    }
    // Errors are asked for on the first model step only: both directions predict every start
    // then, and afterwards only the open branches.
    assert_eq!(
        m.batches[..2],
        [(Direction::Forward, n), (Direction::Backward, n)]
    );
    // A growth below 1 is refused.
    let mut paths = vec![PathState::new(mode, &mut Xoshiro256PlusPlus::seed_from_u64(0)); 1];
    let mut floats = vec![0f32; RolloutBuffers::f32_len(1, 1, 1)];
    let mut index = vec![0u32; RolloutBuffers::index_len(1)];
    let mut buf = RolloutBuffers::new::<()>(1, 1, &mut paths, &mut floats, &mut index).unwrap();
    let bad = RolloutMode::AdaptiveSplit {
        horizon: 2,
        growth: [0.5, 1.0],
    };
    let r = run(
        bad,
        &mut m,
        &mut AlwaysValid,
        &mut |_: &Transition<'_>| {},
        &mut Xoshiro256PlusPlus::seed_from_u64(0),
        &[0.0],
        &[0.0],
        &mut buf,
    );
    assert_eq!(r.unwrap_err(), RolloutError::InvalidGrowth);
}

#[test]
fn epsilon_calibrated_on_unbounded_paths_binds() {
    // One-step errors vary between start states (0.05 to 0.25, in path order, both directions).
    let n = 200;
    let h = 6;
    let errors = |dir: Direction| {
        let mut row = 0usize;
        move |d: Direction, _| {
            let i = row;
            if d == dir {
                row += 1;
            }
            0.05 + 0.2 * ((i * 37) % n) as f32 / n as f32
        }
    };
    let mut m = Line {
        err: {
            let (mut f, mut b) = (errors(Direction::Forward), errors(Direction::Backward));
            move |d: Direction, s| match d {
                Direction::Forward => f(d, s),
                Direction::Backward => b(d, s),
            }
        },
        batches: vec![],
    };
    let unbounded = RolloutMode::AdaptiveError {
        horizon: h,
        epsilon: f32::INFINITY,
    };
    let (c, paths) = run_line(unbounded, n, &mut m, &mut AlwaysValid, 3);
    assert_eq!(
        c.kept.len(),
        n * h as usize,
        "without a bound every path keeps H"
    );
    let mut acc: Vec<f32> = paths.iter().flat_map(PathState::kept_errors).collect();
    let eps = dembpo_core::rollout::calibrate_epsilon(&mut acc, 0.5, 1.0).unwrap();
    let bounded = RolloutMode::AdaptiveError {
        horizon: h,
        epsilon: eps,
    };
    let (c, paths) = run_line(bounded, n, &mut m, &mut AlwaysValid, 3);
    let short = paths
        .iter()
        .filter(|p| p.kept(Direction::Forward) + p.kept(Direction::Backward) < h)
        .count();
    // ε binds: a good share of paths end before H, and none goes past its ε.
    assert!(
        short > n / 10,
        "ε = {eps}: {short} of {n} paths ended early"
    );
    assert!(c.kept.len() < n * h as usize);
    for p in &paths {
        for d in Direction::BOTH {
            assert!(p.accumulated_error(d) <= eps, "{eps}");
        }
    }
}
