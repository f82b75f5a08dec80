//! What the fuzz target does with one input, shared with the regression test
//! (`tests/regressions.rs`) that replays every crash the fuzzer ever found.

use dembpo_core::rollout::{
    AlwaysValid, CoreRolloutModel, PathState, RolloutBuffers, RolloutMode, Transition, run,
};
use dembpo_core::weights::BlobView;
use dembpo_core::{EliteChoice, Ensemble, Mlp, ReversePolicy, TanhGaussianActor};
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The fuzz target: `data[0]` is a control byte (bit 0: reseal the CRC), the rest the blob.
pub fn exercise_with_control(data: &[u8]) {
    let Some((&control, blob)) = data.split_first() else {
        return;
    };
    let mut buf = [0u8; 1 << 16];
    let n = blob.len().min(buf.len());
    buf[..n].copy_from_slice(&blob[..n]);
    if control & 1 == 1 && n >= 4 {
        let c = dembpo_core::crc32::crc32(&buf[..n - 4]);
        buf[n - 4..n].copy_from_slice(&c.to_le_bytes());
    }
    exercise(&buf[..n]);
}

/// Parses `bytes` as every engine and runs whatever parses on zero and unit inputs. Must never
/// panic.
pub fn exercise(bytes: &[u8]) {
    let _ = BlobView::<8>::parse(bytes);
    let zeros = [0.0f32; 64];
    let ones = [1.0f32; 64];
    let mut out = [0.0f32; 64];
    let mut out2 = [0.0f32; 64];
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    if let Ok(mut m) = Mlp::<8, 64>::from_blob(bytes) {
        let (i, o) = (m.input_dim(), m.output_dim());
        let _ = m.forward_into(&ones[..i.min(64)], &mut out[..o.min(64)]);
        let _ = m.forward_into(&zeros[..i.min(64) / 2], &mut out[..o.min(64)]);
    }
    if let Ok(mut a) = TanhGaussianActor::<8, 64>::from_blob(bytes) {
        let (s, ad) = (a.state_dim().min(64), a.action_dim().min(32));
        let _ = a.act_deterministic_into(&ones[..s], &mut out[..ad]);
        let _ = a.act_sample_into(&ones[..s], &mut rng, &mut out[..ad]);
        let (m, l) = out.split_at_mut(32);
        let _ = a.mean_log_std_into(&zeros[..s], &mut m[..ad], &mut l[..ad]);
        let _ = a.to_env_units_into(&zeros[..ad], &mut out2[..ad]);
    }
    if let Ok(mut r) = ReversePolicy::<8, 64>::from_blob(bytes) {
        let (s, ad) = (r.state_dim().min(64), r.action_dim().min(32));
        let _ = r.sample_into(&ones[..s], &mut rng, &mut out[..ad]);
    }
    if let Ok(mut e) = Ensemble::<8, 64, 8>::from_blob(bytes) {
        let (s, a, t, m) = (
            e.state_dim().min(64),
            e.action_dim().min(64),
            e.target_dim().min(64),
            e.members(),
        );
        for k in 0..m {
            let (mu, lv) = out.split_at_mut(32);
            let _ = e.member_gaussian_into(
                k,
                &ones[..s],
                &zeros[..a],
                &mut mu[..t.min(32)],
                &mut lv[..t.min(32)],
            );
        }
        let mut r = 0.0;
        let _ = e.step_into(
            &ones[..s],
            &ones[..a],
            EliteChoice::Random,
            &mut rng,
            &mut out[..s],
            &mut r,
        );
        let _ =
            e.step_with_disagreement_into(&ones[..s], &ones[..a], &mut rng, &mut out2[..s], &mut r);
        let _ = e.elite_disagreement(&zeros[..s], &zeros[..a]);
        // A short adaptive-error rollout driven by the ensemble in both directions needs a
        // policy; exercise the driver with the core model only when an actor/reverse exist —
        // here just check the buffers/driver reject the mismatched shape without panicking.
        let mode = RolloutMode::AdaptiveError {
            horizon: 3,
            epsilon: 1.0,
        };
        let mut paths = [PathState::new(mode, &mut rng); 2];
        let mut floats = [0.0f32; 2048];
        let mut index = [0u32; 4];
        if let Ok(mut buf) = RolloutBuffers::new::<()>(s, a, &mut paths, &mut floats, &mut index) {
            let mut model = CoreRolloutModel::<8, 64, 8, 8, 64> {
                forward: None,
                backward: None,
            };
            let mut sink = |_: &Transition<'_>| {};
            let starts = [0.0f32; 128];
            let _ = run(
                mode,
                &mut model,
                &mut AlwaysValid,
                &mut sink,
                &mut rng,
                &starts[..2 * s],
                &starts[..2 * s],
                &mut buf,
            );
        }
    }
}
