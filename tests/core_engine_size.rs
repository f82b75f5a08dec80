//! Prints the byte size of the Hopper-preset inference engines (issue 3 acceptance) and checks
//! that the preset blobs load into them. Run with `-- --nocapture` to see the numbers.

mod core_common;

use core_common::*;
use dembpo_core::EliteChoice;
use rand::SeedableRng;

#[test]
fn hopper_preset_engine_sizes() {
    let ens_blob = hopper_ensemble_blob(1);
    let actor_blob = hopper_actor_blob(2);
    let mut ens = HopperEnsemble::from_blob(&ens_blob).unwrap();
    let mut actor = HopperActor::from_blob(&actor_blob).unwrap();
    let ens_engine = core::mem::size_of::<HopperEnsemble<'static>>();
    let actor_engine = core::mem::size_of::<HopperActor<'static>>();
    println!("Hopper preset (7 members x 4x200 SiLU, 14 -> 24; actor 11 -> 256 -> 256 -> 6):");
    println!(
        "  ensemble engine: {ens_engine} bytes (RAM), blob {} bytes (flash)",
        ens_blob.len()
    );
    println!(
        "  actor engine:    {actor_engine} bytes (RAM), blob {} bytes (flash)",
        actor_blob.len()
    );
    println!(
        "  total: {} bytes RAM + {} bytes weights",
        ens_engine + actor_engine,
        ens_blob.len() + actor_blob.len()
    );
    let ens_bf16 = hopper_ensemble_blob_with(1, dembpo_core::weights::WeightDtype::Bf16);
    println!(
        "  ensemble blob with bf16 weights: {} bytes (flash)",
        ens_bf16.len()
    );
    // Every W entry shrinks from 4 to 2 bytes (all counts even: no padding).
    let weights = 7 * (14 * 200 + 3 * 200 * 200 + 200 * 24);
    assert_eq!(ens_blob.len() - ens_bf16.len(), 2 * weights);
    assert!(HopperEnsemble::from_blob(&ens_bf16).is_ok());
    // The blob is exactly header + f32 payload + CRC: 7·(14·200+200 + 3·(200·200+200)
    // + 200·24+24 + 2·12) + 2·14 + 2·12 floats.
    let floats = 7 * (14 * 200 + 200 + 3 * (200 * 200 + 200) + 200 * 24 + 24 + 24) + 28 + 24;
    // Header: 28 fixed + 5 layer entries · 4 + 5 elites · 2 = 58, padded to 60; CRC 4.
    assert_eq!(ens_blob.len(), 4 * floats + 60 + 4);
    // And both run.
    let s = [0.1f32; HOPPER_S];
    let mut a = [0.0f32; HOPPER_A];
    actor.act_deterministic_into(&s, &mut a).unwrap();
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(0);
    let (mut next, mut r) = ([0.0f32; HOPPER_S], 0.0f32);
    ens.step_into(&s, &a, EliteChoice::Random, &mut rng, &mut next, &mut r)
        .unwrap();
    assert!(next.iter().all(|x| x.is_finite()) && r.is_finite());
}
