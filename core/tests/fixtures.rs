//! Golden fixtures: blobs written by `fixtures/core/make_fixtures.py` (an independent encoder)
#![allow(clippy::needless_range_loop)]
//! with float64 reference outputs; the core must reproduce them within 1e-6 (relative to
//! max(1, |expected|)).

use dembpo_core::gaussian::tanh_gaussian_sample_into;
use dembpo_core::{Direction, Ensemble, Mlp, ReversePolicy, TanhGaussianActor};

const TOL: f64 = 1e-6;

struct Expected(Vec<(String, Vec<f64>)>);

impl Expected {
    fn parse(text: &str) -> Self {
        let rows = text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(|l| {
                let mut it = l.split_whitespace();
                let key = it.next().unwrap().to_string();
                (key, it.map(|v| v.parse::<f64>().unwrap()).collect())
            })
            .collect();
        Self(rows)
    }
    fn get(&self, key: &str) -> &[f64] {
        &self
            .0
            .iter()
            .find(|(k, _)| k == key)
            .unwrap_or_else(|| panic!("missing {key}"))
            .1
    }
    fn get_f32(&self, key: &str) -> Vec<f32> {
        self.get(key).iter().map(|&v| v as f32).collect()
    }
    fn cases(&self) -> usize {
        self.0
            .iter()
            .filter(|(k, _)| k.ends_with(".input") || k.ends_with(".state"))
            .count()
    }
}

fn assert_close(what: &str, got: &[f32], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let mut worst = 0.0f64;
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (f64::from(g) - w).abs() / w.abs().max(1.0);
        assert!(
            err <= TOL,
            "{what}[{i}]: got {g}, want {w} (rel err {err:e})"
        );
        worst = worst.max(err);
    }
    worst
}

#[test]
fn mlp_fixture() {
    let ex = Expected::parse(include_str!("../../fixtures/core/mlp.expected.txt"));
    let mut net = Mlp::<4, 16>::from_blob(include_bytes!("../../fixtures/core/mlp.bin")).unwrap();
    let mut worst = 0.0f64;
    for c in 0..ex.cases() {
        let mut out = [0.0f32; 1];
        net.forward_into(&ex.get_f32(&format!("case{c}.input")), &mut out)
            .unwrap();
        worst = worst.max(assert_close(
            "mlp",
            &out,
            ex.get(&format!("case{c}.output")),
        ));
    }
    println!("mlp: worst relative error {worst:e}");
}

#[test]
fn actor_fixture() {
    let ex = Expected::parse(include_str!("../../fixtures/core/actor.expected.txt"));
    let blob = include_bytes!("../../fixtures/core/actor.bin");
    let mut actor = TanhGaussianActor::<4, 16>::from_blob(blob).unwrap();
    assert_eq!((actor.state_dim(), actor.action_dim()), (4, 3));
    for c in 0..ex.cases() {
        let k = |s: &str| format!("case{c}.{s}");
        let obs = ex.get_f32(&k("input"));
        let (mut mean, mut ls, mut act, mut env) = ([0f32; 3], [0f32; 3], [0f32; 3], [0f32; 3]);
        actor.mean_log_std_into(&obs, &mut mean, &mut ls).unwrap();
        assert_close("actor mean", &mean, ex.get(&k("mean")));
        assert_close("actor log_std", &ls, ex.get(&k("log_std")));
        actor.act_deterministic_into(&obs, &mut act).unwrap();
        assert_close("actor action", &act, ex.get(&k("action")));
        actor.to_env_units_into(&act, &mut env).unwrap();
        assert_close("actor env action", &env, ex.get(&k("env_action")));
        let mut sample = [0f32; 3];
        let logp = tanh_gaussian_sample_into(&mean, &ls, &ex.get_f32(&k("eps")), &mut sample);
        assert_close("actor sample", &sample, ex.get(&k("sample")));
        assert_close("actor sample logp", &[logp], ex.get(&k("sample_logp")));
    }
}

#[test]
fn reverse_policy_fixture() {
    let ex = Expected::parse(include_str!("../../fixtures/core/reverse.expected.txt"));
    let blob = include_bytes!("../../fixtures/core/reverse.bin");
    let mut rp = ReversePolicy::<4, 16>::from_blob(blob).unwrap();
    for c in 0..ex.cases() {
        let k = |s: &str| format!("case{c}.{s}");
        let (mut mean, mut lv) = ([0f32; 3], [0f32; 3]);
        rp.gaussian_into(&ex.get_f32(&k("input")), &mut mean, &mut lv)
            .unwrap();
        assert_close("reverse mean", &mean, ex.get(&k("mean")));
        assert_close("reverse logvar", &lv, ex.get(&k("logvar")));
    }
}

fn check_ensemble(blob: &[u8], text: &str, direction: Direction) {
    let ex = Expected::parse(text);
    let mut ens = Ensemble::<4, 16, 3>::from_blob(blob).unwrap();
    assert_eq!(ens.direction(), direction);
    assert_eq!(ens.elites(), &[2, 0]);
    let t = ens.target_dim();
    let mut worst = 0.0f64;
    for c in 0..ex.cases() {
        let k = |s: &str| format!("case{c}.{s}");
        let (s, a) = (ex.get_f32(&k("state")), ex.get_f32(&k("action")));
        let (mut means, mut lvs) = ([0f32; 15], [0f32; 15]);
        ens.all_members_into(&s, &a, &mut means, &mut lvs).unwrap();
        for m in 0..3 {
            let (mu, lv) = (&means[m * t..(m + 1) * t], &lvs[m * t..(m + 1) * t]);
            worst = worst.max(assert_close(
                "mean_std",
                mu,
                ex.get(&k(&format!("member{m}.mean_std"))),
            ));
            worst = worst.max(assert_close(
                "logvar_std",
                lv,
                ex.get(&k(&format!("member{m}.logvar_std"))),
            ));
            let (mut dm, mut dl) = ([0f32; 5], [0f32; 5]);
            ens.destandardise_into(mu, lv, &mut dm, &mut dl).unwrap();
            assert_close("mean", &dm, ex.get(&k(&format!("member{m}.mean"))));
            assert_close("logvar", &dl, ex.get(&k(&format!("member{m}.logvar"))));
            let (mut one_m, mut one_l) = ([0f32; 5], [0f32; 5]);
            ens.member_gaussian_into(m, &s, &a, &mut one_m, &mut one_l)
                .unwrap();
            assert_eq!(&one_m[..], mu);
        }
        let d = ens.elite_disagreement(&s, &a).unwrap();
        assert_close("disagreement", &[d], ex.get(&k("disagreement")));
    }
    println!("ensemble {direction:?}: worst relative error {worst:e}");
}

#[test]
fn ensemble_fixtures() {
    check_ensemble(
        include_bytes!("../../fixtures/core/ensemble_fwd.bin"),
        include_str!("../../fixtures/core/ensemble_fwd.expected.txt"),
        Direction::Forward,
    );
    check_ensemble(
        include_bytes!("../../fixtures/core/ensemble_bwd.bin"),
        include_str!("../../fixtures/core/ensemble_bwd.expected.txt"),
        Direction::Backward,
    );
}

/// bf16 W matrices (the Python generator rounds them itself): the core reproduces the float64
/// forward pass of the rounded weights to the same 1e-6, and the blob is about half the size.
#[test]
fn ensemble_bf16_fixture() {
    let blob = include_bytes!("../../fixtures/core/ensemble_fwd_bf16.bin");
    let view = dembpo_core::weights::BlobView::<4>::parse(blob).unwrap();
    assert_eq!(
        view.header().weight_dtype,
        dembpo_core::weights::WeightDtype::Bf16
    );
    assert!(blob.len() < include_bytes!("../../fixtures/core/ensemble_fwd.bin").len() * 6 / 10);
    check_ensemble(
        blob,
        include_str!("../../fixtures/core/ensemble_fwd_bf16.expected.txt"),
        Direction::Forward,
    );
}

#[test]
fn ensemble_step_samples_around_the_destandardised_mean() {
    use dembpo_core::EliteChoice;
    use rand_core::SeedableRng;
    let blob = include_bytes!("../../fixtures/core/ensemble_bwd.bin");
    let mut ens = Ensemble::<4, 16, 3>::from_blob(blob).unwrap();
    let (s, a) = ([0.3f32, -0.2, 1.0, 0.5], [0.1f32, -0.4]);
    let (mut mu, mut lv, mut dm, mut dl) = ([0f32; 5], [0f32; 5], [0f32; 5], [0f32; 5]);
    ens.member_gaussian_into(1, &s, &a, &mut mu, &mut lv)
        .unwrap();
    ens.destandardise_into(&mu, &lv, &mut dm, &mut dl).unwrap();
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
    let n = 20_000;
    let mut sum = [0f64; 5];
    for _ in 0..n {
        let (mut other, mut r) = ([0f32; 4], 0f32);
        let m = ens
            .step_into(&s, &a, EliteChoice::Member(1), &mut rng, &mut other, &mut r)
            .unwrap();
        assert_eq!(m, 1);
        for i in 0..4 {
            sum[i] += f64::from(other[i]);
        }
        sum[4] += f64::from(r);
    }
    for i in 0..5 {
        let want = if i < 4 {
            f64::from(s[i] + dm[i])
        } else {
            f64::from(dm[i])
        };
        let sd = f64::from((0.5 * dl[i]).exp());
        let got = sum[i] / f64::from(n);
        assert!(
            (got - want).abs() < 5.0 * sd / f64::from(n).sqrt() + 1e-6,
            "dim {i}: {got} vs {want}"
        );
    }
    // Random elite choice only ever picks elites.
    for _ in 0..50 {
        let (mut other, mut r) = ([0f32; 4], 0f32);
        let m = ens
            .step_into(&s, &a, EliteChoice::Random, &mut rng, &mut other, &mut r)
            .unwrap();
        assert!(m == 2 || m == 0);
        let (m2, d) = ens
            .step_with_disagreement_into(&s, &a, &mut rng, &mut other, &mut r)
            .unwrap();
        assert!((m2 == 2 || m2 == 0) && d > 0.0);
    }
    assert!(
        ens.step_into(
            &s,
            &a,
            EliteChoice::Member(3),
            &mut rng,
            &mut [0f32; 4],
            &mut 0.0
        )
        .is_err()
    );
    assert!(
        ens.step_into(
            &s[..3],
            &a,
            EliteChoice::Random,
            &mut rng,
            &mut [0f32; 4],
            &mut 0.0
        )
        .is_err()
    );
}

#[test]
fn capacities_are_enforced() {
    use dembpo_core::weights::WeightError;
    let blob = include_bytes!("../../fixtures/core/ensemble_fwd.bin");
    assert_eq!(
        Ensemble::<4, 16, 2>::from_blob(blob).err(),
        Some(WeightError::CapacityExceeded)
    );
    assert_eq!(
        Ensemble::<4, 15, 3>::from_blob(blob).err(),
        Some(WeightError::CapacityExceeded)
    );
    assert_eq!(
        Ensemble::<3, 16, 3>::from_blob(blob).err(),
        Some(WeightError::CapacityExceeded)
    );
    assert!(matches!(
        TanhGaussianActor::<4, 16>::from_blob(blob).err(),
        Some(WeightError::WrongKind { .. })
    ));
}
