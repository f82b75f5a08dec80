//! Replays every input in `regressions/` (crashes the fuzzer found, minimised) through the same
//! code as the fuzz target. Run with `cargo test --manifest-path core/fuzz/Cargo.toml`.

#[test]
fn replay_regressions() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/regressions");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "md") {
            continue;
        }
        // Files are raw fuzzer inputs (control byte + blob).
        let bytes = std::fs::read(&path).unwrap();
        dembpo_core_fuzz::exercise_with_control(&bytes);
        n += 1;
    }
    println!("replayed {n} regression inputs");
}
