//! Export round trip (issue 4): networks trained by the shell's engine, exported into the core's
//! weight format and loaded by `dembpo-core`'s inference, agree with the shell's own forward
//! pass within 1e-5 on random inputs — a critic, SAC's actor, the reverse policy and a dynamics
//! ensemble (Hopper dimensions: S = 11, A = 3, T = 12).

use std::sync::Arc;

use dembpo::nn::backend::DEFAULT_THREADS;
use dembpo::nn::core_weights::{
    EnsembleExport, export_actor, export_ensemble, export_mlp, export_reverse,
};
use dembpo::nn::ensemble::{EnsembleSpec, GaussianEnsemble};
use dembpo::nn::init::fill_uniform;
use dembpo::nn::loss::{gaussian_nll_with_grad, mse_with_grad};
use dembpo::nn::tanh_gaussian::{
    TanhGaussianWorkspace, backward_with_workspace, sample_with_workspace,
};
use dembpo::nn::{
    Activation, Adam, AdamConfig, Backward, GaussianHead, Gemm, MeanSquash, Mlp, MlpSpec,
    Standardizer,
};
use dembpo_core::Direction;
use dembpo_core::gaussian::{REVERSE_LOGVAR_MAX, REVERSE_LOGVAR_MIN};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

const S: usize = 11;
const A: usize = 3;
const T: usize = S + 1;
const ROWS: usize = 64;
const STEPS: usize = 20;
const TOL: f32 = 1e-5;
/// Core engine capacities: layers, widest layer, members.
const L: usize = 8;
const W: usize = 256;
const E: usize = 7;

fn gemm() -> Arc<dyn Gemm<f32>> {
    dembpo::nn::backend::default_f32(DEFAULT_THREADS).unwrap()
}

fn random(n: usize, scale: f64, rng: &mut Xoshiro256PlusPlus) -> Vec<f32> {
    let mut v = vec![0.0; n];
    fill_uniform(&mut v, scale, rng);
    v
}

/// A standardiser fitted on random data with a non-trivial mean and spread.
fn fitted(dim: usize, rng: &mut Xoshiro256PlusPlus) -> Standardizer<f32> {
    let mut rows = random(512 * dim, 1.0, rng);
    for (i, v) in rows.iter_mut().enumerate() {
        *v = *v * (1.0 + (i % dim) as f32) + 0.3 * (i % dim) as f32;
    }
    let mut s = Standardizer::identity(dim);
    s.fit(&rows).unwrap();
    s
}

fn standardized(norm: &Standardizer<f32>, x: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0; x.len()];
    norm.apply_into(x, &mut out).unwrap();
    out
}

fn assert_close(what: &str, shell: &[f32], core: &[f32]) {
    assert_eq!(shell.len(), core.len());
    let worst = shell
        .iter()
        .zip(core)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("{what}: worst difference {worst:e}");
    assert!(worst <= TOL, "{what}: shell and core differ by {worst:e}");
}

/// A few MSE steps towards random targets, so that the exported weights are trained ones.
fn train_mse(mlp: &mut Mlp<f32>, x: &[f32], rng: &mut Xoshiro256PlusPlus) {
    let mut ws = mlp.workspace(ROWS);
    let mut adam = Adam::new(AdamConfig::with_lr(1e-3), mlp.params());
    let target = random(ROWS * mlp.outputs(), 1.0, rng);
    let mut grad = vec![0.0; target.len()];
    for _ in 0..STEPS {
        mlp.params_mut().zero_grad();
        let y = mlp.forward_with_workspace(x, &mut ws).unwrap();
        mse_with_grad(y, &target, 1.0, &mut grad);
        mlp.backward_with_workspace(&grad, &mut ws, Backward::PARAMS)
            .unwrap();
        adam.step(mlp.params_mut()).unwrap();
    }
}

#[test]
fn critic_round_trip() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(10);
    let mut critic = Mlp::new(
        MlpSpec::plain(S + A, &[256, 256], 1, Activation::Relu),
        gemm(),
        &mut rng,
    )
    .unwrap();
    let norm = fitted(S + A, &mut rng);
    let x = random(ROWS * (S + A), 2.0, &mut rng);
    train_mse(&mut critic, &standardized(&norm, &x), &mut rng);
    let blob = export_mlp(&critic, &norm).unwrap();
    let mut core = dembpo_core::Mlp::<L, W>::from_blob(&blob).unwrap();
    let mut shell_q = vec![0.0; ROWS];
    let mut ws = critic.predict_workspace(ROWS);
    critic
        .predict_with_workspace(&standardized(&norm, &x), &mut ws, &mut shell_q)
        .unwrap();
    let mut core_q = vec![0.0; ROWS];
    for (r, q) in core_q.iter_mut().enumerate() {
        let row = &x[r * (S + A)..(r + 1) * (S + A)];
        core.forward_parts_into(&[&row[..S], &row[S..]], std::slice::from_mut(q))
            .unwrap();
    }
    assert_close("critic Q", &shell_q, &core_q);
}

#[test]
fn actor_round_trip() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    let mut actor = Mlp::new(
        MlpSpec::plain(S, &[256, 256], 2 * A, Activation::Relu),
        gemm(),
        &mut rng,
    )
    .unwrap();
    let norm = fitted(S, &mut rng);
    let obs = random(ROWS * S, 2.0, &mut rng);
    let obs_std = standardized(&norm, &obs);
    // a few steps of an entropy-like objective through the tanh-Gaussian head
    let mut ws = actor.workspace(ROWS);
    let mut tg = TanhGaussianWorkspace::new(A, ROWS);
    let mut adam = Adam::new(AdamConfig::with_lr(3e-4), actor.params());
    let noise = random(ROWS * A, 1.0, &mut rng);
    let mut grad_raw = vec![0.0; ROWS * 2 * A];
    for _ in 0..STEPS {
        actor.params_mut().zero_grad();
        let raw = actor.forward_with_workspace(&obs_std, &mut ws).unwrap();
        sample_with_workspace(raw, &noise, &mut tg).unwrap();
        let grad_action = vec![0.1; ROWS * A];
        let grad_logp = vec![1.0 / ROWS as f32; ROWS];
        backward_with_workspace(&tg, &grad_action, &grad_logp, &mut grad_raw).unwrap();
        actor
            .backward_with_workspace(&grad_raw, &mut ws, Backward::PARAMS)
            .unwrap();
        adam.step(actor.params_mut()).unwrap();
    }
    let (scale, offset) = ([0.5f32, 1.0, 2.0], [0.0f32, 0.1, -0.2]);
    let blob = export_actor(&actor, &norm, &scale, &offset).unwrap();
    let mut core = dembpo_core::TanhGaussianActor::<L, W>::from_blob(&blob).unwrap();
    let mut raw = vec![0.0; ROWS * 2 * A];
    let mut pws = actor.predict_workspace(ROWS);
    actor
        .predict_with_workspace(&obs_std, &mut pws, &mut raw)
        .unwrap();
    let (mut shell_mean, mut shell_ls) = (vec![0.0; ROWS * A], vec![0.0; ROWS * A]);
    let (mut core_mean, mut core_ls) = (vec![0.0; ROWS * A], vec![0.0; ROWS * A]);
    for r in 0..ROWS {
        for j in 0..A {
            shell_mean[r * A + j] = raw[r * 2 * A + j];
            shell_ls[r * A + j] = dembpo_core::gaussian::clamp_log_std(raw[r * 2 * A + A + j]);
        }
        core.mean_log_std_into(
            &obs[r * S..(r + 1) * S],
            &mut core_mean[r * A..(r + 1) * A],
            &mut core_ls[r * A..(r + 1) * A],
        )
        .unwrap();
    }
    assert_close("actor mean", &shell_mean, &core_mean);
    assert_close("actor log-std", &shell_ls, &core_ls);
}

#[test]
fn reverse_policy_round_trip() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    let mut net = Mlp::new(
        MlpSpec::plain(S, &[256, 256], 2 * A, Activation::Relu),
        gemm(),
        &mut rng,
    )
    .unwrap();
    let head = GaussianHead::fixed(
        1,
        A,
        MeanSquash::Tanh,
        f64::from(REVERSE_LOGVAR_MIN),
        f64::from(REVERSE_LOGVAR_MAX),
    );
    let norm = fitted(S, &mut rng);
    let next = random(ROWS * S, 2.0, &mut rng);
    let next_std = standardized(&norm, &next);
    let actions = random(ROWS * A, 1.0, &mut rng);
    // maximum likelihood, as the reverse policy is trained (docs/design.md §1.4)
    let mut ws = net.workspace(ROWS);
    let mut adam = Adam::new(AdamConfig::with_lr(3e-4), net.params());
    let n = ROWS * A;
    let (mut mean, mut logvar, mut gm, mut gl) =
        (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut graw = vec![0.0; 2 * n];
    for _ in 0..STEPS {
        net.params_mut().zero_grad();
        let raw = net
            .forward_with_workspace(&next_std, &mut ws)
            .unwrap()
            .to_vec();
        head.forward_into(net.params(), &raw, &mut mean, &mut logvar)
            .unwrap();
        gaussian_nll_with_grad(&mean, &logvar, &actions, 1, &mut gm, &mut gl, None);
        head.backward(net.params_mut(), &raw, &gm, &gl, &mut graw)
            .unwrap();
        net.backward_with_workspace(&graw, &mut ws, Backward::PARAMS)
            .unwrap();
        adam.step(net.params_mut()).unwrap();
    }
    let blob = export_reverse(&net, &head, &norm).unwrap();
    let mut core = dembpo_core::ReversePolicy::<L, W>::from_blob(&blob).unwrap();
    let mut raw = vec![0.0; 2 * n];
    let mut pws = net.predict_workspace(ROWS);
    net.predict_with_workspace(&next_std, &mut pws, &mut raw)
        .unwrap();
    head.forward_into(net.params(), &raw, &mut mean, &mut logvar)
        .unwrap();
    let (mut core_mean, mut core_lv) = (vec![0.0; n], vec![0.0; n]);
    for r in 0..ROWS {
        core.gaussian_into(
            &next[r * S..(r + 1) * S],
            &mut core_mean[r * A..(r + 1) * A],
            &mut core_lv[r * A..(r + 1) * A],
        )
        .unwrap();
    }
    assert_close("reverse mean", &mean, &core_mean);
    assert_close("reverse logvar", &logvar, &core_lv);
}

#[test]
fn dynamics_ensemble_round_trip() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(13);
    let mut ens =
        GaussianEnsemble::new(&EnsembleSpec::mbpo(E, S + A, T), gemm(), &mut rng).unwrap();
    let input = fitted(S + A, &mut rng);
    let target = fitted(T, &mut rng);
    // each member its own rows, as bootstrapped training has it
    let x = random(E * ROWS * (S + A), 2.0, &mut rng);
    let y = random(E * ROWS * T, 1.0, &mut rng);
    let mut ws = ens.workspace(ROWS);
    let mut adam = Adam::new(AdamConfig::with_lr(1e-3), ens.params());
    let x_std = standardized(&input, &x);
    for _ in 0..STEPS {
        ens.nll_step_with_workspace(&x_std, &y, &mut ws, &mut adam)
            .unwrap();
    }
    let elites = [0u16, 2, 3, 5, 6];
    let meta = EnsembleExport {
        state_dim: S,
        action_dim: A,
        direction: Direction::Forward,
        input: &input,
        target: &target,
        elites: &elites,
    };
    let blob = export_ensemble(&ens, &meta).unwrap();
    let mut core = dembpo_core::Ensemble::<L, W, E>::from_blob(&blob).unwrap();
    assert_eq!(core.elites(), &elites);
    // the same ROWS states for every member: the core evaluates all members on one input
    let states = random(ROWS * (S + A), 2.0, &mut rng);
    let mut shared = Vec::with_capacity(E * states.len());
    for _ in 0..E {
        shared.extend_from_slice(&standardized(&input, &states));
    }
    let n = E * ROWS * T;
    let (mut mean, mut logvar) = (vec![0.0; n], vec![0.0; n]);
    let mut pws = ens.predict_workspace(ROWS);
    ens.predict_with_workspace(&shared, &mut pws, &mut mean, &mut logvar)
        .unwrap();
    let (mut core_mean, mut core_lv) = (vec![0.0; n], vec![0.0; n]);
    let (mut m_row, mut l_row) = (vec![0.0; E * T], vec![0.0; E * T]);
    for r in 0..ROWS {
        let row = &states[r * (S + A)..(r + 1) * (S + A)];
        core.all_members_into(&row[..S], &row[S..], &mut m_row, &mut l_row)
            .unwrap();
        for e in 0..E {
            let dst = (e * ROWS + r) * T;
            core_mean[dst..dst + T].copy_from_slice(&m_row[e * T..(e + 1) * T]);
            core_lv[dst..dst + T].copy_from_slice(&l_row[e * T..(e + 1) * T]);
        }
    }
    assert_close("ensemble mean", &mean, &core_mean);
    assert_close("ensemble logvar", &logvar, &core_lv);
}

/// Fixed actions per row, so the core can be asked about the same `(state, action)` pairs.
struct Fixed<'a>(&'a [f32]);
impl dembpo::model::rollout::BatchPolicy for Fixed<'_> {
    fn sample_actions_into(
        &mut self,
        _: &[f32],
        _: &mut dyn rand::RngCore,
        actions: &mut [f32],
    ) -> Result<(), dembpo::nn::NnError> {
        actions.copy_from_slice(&self.0[..actions.len()]);
        Ok(())
    }
}

/// The shell's batched rollout step and the core's `elite_disagreement` give one error per
/// row, the same one: the elites' mean pairwise W2 over the next state's outputs, without the
/// reward (docs/rollout.md §1, step 2). A model whose members disagree mostly about the reward
/// (here: a reward of pure noise) shows the difference between the two measures.
#[test]
fn rollout_error_is_the_cores_elite_disagreement_over_states() {
    use dembpo::model::rollout::{GemmRolloutModel, RolloutScratch};
    use dembpo::model::{DynamicsConfig, DynamicsModel, Transitions};
    use dembpo_core::rollout::{BatchModel, StepOut};

    let mut rng = Xoshiro256PlusPlus::seed_from_u64(17);
    let n = 1500;
    let (obs, actions) = (random(n * S, 1.0, &mut rng), random(n * A, 1.0, &mut rng));
    let next: Vec<f32> = (0..n * S)
        .map(|i| 0.9 * obs[i] + 0.1 * actions[(i / S) * A + (i % S) % A])
        .collect();
    let rewards = random(n, 3.0, &mut rng);
    let data = Transitions {
        obs: &obs,
        actions: &actions,
        rewards: &rewards,
        next_obs: &next,
        obs_dim: S,
        act_dim: A,
    };
    let cfg = DynamicsConfig {
        hidden: vec![32, 32],
        members: 5,
        elites: 4,
        max_epochs: Some(5),
        ..DynamicsConfig::mbpo(Direction::Forward)
    };
    let mut model = DynamicsModel::new(cfg, S, A, gemm(), 3).unwrap();
    model.train(&data).unwrap();

    let rows = 40;
    let (states, acts) = (
        random(rows * S, 1.0, &mut rng),
        random(rows * A, 0.5, &mut rng),
    );
    let (mut a_out, mut s_out) = (vec![0.0; rows * A], vec![0.0; rows * S]);
    let (mut r_out, mut errors) = (vec![0.0; rows], vec![0.0; rows]);
    let mut policy = Fixed(&acts);
    let mut scratch = RolloutScratch::default();
    let mut gemm_model = GemmRolloutModel {
        forward: &model,
        backward: None,
        policy: &mut policy,
        reverse_policy: None,
        scratch: &mut scratch,
    };
    let out = StepOut {
        actions: &mut a_out,
        states: &mut s_out,
        rewards: &mut r_out,
        errors: &mut errors,
    };
    gemm_model
        .step_batch(Direction::Forward, &states, true, &mut rng, out)
        .unwrap();

    let file = dembpo::rl::network_files::ensemble_file("forward_model", &model).unwrap();
    let mut core = dembpo_core::Ensemble::<L, W, E>::from_blob(&file.blob).unwrap();
    let core_errors: Vec<f32> = (0..rows)
        .map(|r| {
            let (s, a) = (&states[r * S..(r + 1) * S], &acts[r * A..(r + 1) * A]);
            core.elite_disagreement(s, a).unwrap()
        })
        .collect();
    assert!(errors.iter().all(|&e| e > 0.0), "{errors:?}");
    assert_close("one-step error", &errors, &core_errors);

    // By hand from every member's standardised Gaussian: the state outputs give the core's
    // figure, and counting the reward as well would give a larger one on every row.
    let elites: Vec<usize> = core.elites().iter().map(|&e| usize::from(e)).collect();
    let members = core.members();
    let (mut m_row, mut l_row) = (vec![0.0; members * T], vec![0.0; members * T]);
    for r in 0..rows {
        let (s, a) = (&states[r * S..(r + 1) * S], &acts[r * A..(r + 1) * A]);
        core.all_members_into(s, a, &mut m_row, &mut l_row).unwrap();
        let w2 = |dims: usize| {
            let mut sum = 0.0f64;
            for (k, &i) in elites.iter().enumerate() {
                for &j in &elites[k + 1..] {
                    let d2: f64 = (0..dims)
                        .map(|t| {
                            let (mi, mj) = (m_row[i * T + t] as f64, m_row[j * T + t] as f64);
                            let si = (0.5 * l_row[i * T + t] as f64).exp();
                            let sj = (0.5 * l_row[j * T + t] as f64).exp();
                            (mi - mj).powi(2) + (si - sj).powi(2)
                        })
                        .sum();
                    sum += d2.sqrt();
                }
            }
            sum / (elites.len() * (elites.len() - 1) / 2) as f64
        };
        let (states_only, with_reward) = (w2(S), w2(T));
        assert!(
            (states_only - f64::from(core_errors[r])).abs() <= 1e-4 * states_only.max(1e-3),
            "row {r}: the core's {} against {states_only} over the states",
            core_errors[r]
        );
        assert!(with_reward > states_only, "row {r}");
    }
}
