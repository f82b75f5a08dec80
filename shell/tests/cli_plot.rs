//! `dembpo plot` end to end on synthetic run folders: the PNG decodes at the expected size, the
//! table lists every variant, and bad input gives one line and exit code 2.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dembpo-plot-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_run(dir: &Path, scale: f64) {
    write_run_to(dir, scale, 10);
}

/// A run whose evaluations go from step 0 to `last_eval` × 1000.
fn write_run_to(dir: &Path, scale: f64, last_eval: u32) {
    std::fs::create_dir_all(dir).unwrap();
    let mut csv = String::from(
        "step,eval/return,eval/return_std,eval/return_min,eval/return_max,eval/length\n",
    );
    for i in 0..=last_eval {
        let step = i * 1000;
        csv += &format!("{step},{},0,0,0,1000\n", scale * i as f64);
    }
    std::fs::write(dir.join("eval.csv"), csv).unwrap();
    let mut model = String::from(
        "round,step,model/lambda,model/bias_w2_before,model/bias_w2_after,model/shift_w2_before,model/shift_w2_after,rollout/kept,rollout/terminal\n",
    );
    for r in 0..5 {
        model += &format!(
            "{r},{},{},1.0,0.9,0.5,0.4,100000,{}\n",
            250 * (r + 1),
            0.8 - 0.1 * r as f64,
            2000 + 100 * r
        );
    }
    std::fs::write(dir.join("model.csv"), model).unwrap();
}

/// An experiment folder `name` of two variants × two seeds: dembpo's seeds climb 100 and 101 per
/// 1000 steps, mbpo's 80 and 81.
fn two_variants(name: &str) -> PathBuf {
    let exp = tmp(name);
    for (variant, scale) in [("dembpo", 100.0), ("mbpo", 80.0)] {
        for seed in 0..2 {
            write_run(
                &exp.join(variant).join(format!("seed{seed}")),
                scale + seed as f64,
            );
        }
    }
    exp
}

/// Whether any pixel of the PNG at `path` has the colour `rgb`.
fn has_colour(path: &Path, rgb: [u8; 3]) -> bool {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{:?}", info.color_type);
    buf[..info.buffer_size()]
        .chunks_exact(channels)
        .any(|p| p[..3] == rgb)
}

fn png_size(path: &Path) -> (u32, u32) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    (info.width, info.height)
}

#[test]
fn experiment_plot_and_table() {
    let exp = two_variants("exp");
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args([
            "plot",
            exp.to_str().unwrap(),
            "--reference",
            "900",
            "--reference-label",
            "SAC asymptote",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(png_size(&exp.join("curves.png")), (1000, 640));
    // no --at steps, no figure of them
    assert!(!exp.join("equal-steps.png").exists());
    let table = std::fs::read_to_string(exp.join("results.md")).unwrap();
    assert!(table.contains("| dembpo | 2 | 1005.0 ± 5.0 |"), "{table}");
    assert!(table.contains("| mbpo | 2 | 805.0 ± 5.0 |"), "{table}");
    // Model diagnostics next to each run.
    assert_eq!(
        png_size(&exp.join("dembpo/seed0/model-lambda.png")),
        (1000, 640)
    );
    assert_eq!(png_size(&exp.join("mbpo/seed1/model-w2.png")), (1000, 640));
    // a constant column still draws (its axis is ±5 % of its value), and a share of two columns
    assert_eq!(
        png_size(&exp.join("dembpo/seed1/model-kept.png")),
        (1000, 640)
    );
    assert_eq!(
        png_size(&exp.join("mbpo/seed0/model-episode-ends.png")),
        (1000, 640)
    );
    // and the study's: every variant's mean over its seeds
    assert_eq!(png_size(&exp.join("episode-ends.png")), (1000, 640));
}

#[test]
fn statistics_at_steps_and_thresholds() {
    let exp = two_variants("stats");
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args([
            "plot",
            exp.to_str().unwrap(),
            "--at",
            "5000,20000",
            "--thresholds",
            "500,1000",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = std::fs::read_to_string(exp.join("results.md")).unwrap();
    assert!(
        table.contains("| variant | seeds | final return, mean [95 % CI] | IQM | return at 5000 | return at 20000 | steps to 500 | steps to 1000 |"),
        "{table}"
    );
    // at 5000: 500 and 505; the mean curve reaches 1000 at 10 000 steps (1005), where each seed
    // reaches it too (1000 and 1010); mbpo's never does (805)
    assert!(
        table.contains("| dembpo | 2 | 1005.0 [1000.0, 1010.0] | — | 502.5 [500.0, 505.0] | — (0/2 there) | 5000 (2/2) | 10000 (2/2) |"),
        "{table}"
    );
    assert!(
        table.contains("| mbpo | 2 | 805.0 [800.0, 810.0] | — | 402.5 [400.0, 405.0] | — (0/2 there) | 7000 (2/2) | not reached (0/2) |"),
        "{table}"
    );
    // the step each seed's own curve first reaches each return, over seeds
    assert!(
        table.contains("| variant | seeds | first step a seed reaches 500, mean [95 % CI] | first step a seed reaches 1000, mean [95 % CI] |\n|---|---:|---:|---:|\n| dembpo | 2 | 5000.0 [5000.0, 5000.0] | 10000.0 [10000.0, 10000.0] |\n| mbpo | 2 | 7000.0 [7000.0, 7000.0] | — (0/2 there) |"),
        "{table}"
    );
    // every seed at 5000, the step both variants reached: one column (return, then area), two
    // lines a panel, in the curves' colours (dembpo blue, mbpo vermilion)
    let strips = exp.join("equal-steps.png");
    assert_eq!(png_size(&strips), (610, 396));
    assert!(has_colour(&strips, [0, 114, 178]));
    assert!(has_colour(&strips, [213, 94, 0]));
    assert!(
        !has_colour(&strips, [0, 158, 115]),
        "a third variant's colour"
    );
    // the area under each curve to 5000 steps (returns climbing linearly from 0): 2.5 × the
    // climb per 1000 steps; nobody is at 20 000
    assert!(
        table.contains("| variant | seeds | mean return to 5000 (AUC) [95 % CI] | mean return to 20000 (AUC) [95 % CI] |\n|---|---:|---:|---:|\n| dembpo | 2 | 251.2 [250.0, 252.5] | — (0/2 there) |\n| mbpo | 2 | 201.2 [200.0, 202.5] | — (0/2 there) |"),
        "{table}"
    );
    // a step nobody reached draws no figure, and is no error
    let none = two_variants("stats-unreached");
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(["plot", none.to_str().unwrap(), "--at", "20000"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(none.join("curves.png").exists());
    assert!(!none.join("equal-steps.png").exists());
    for (flag, value, why) in [
        (
            "--at",
            "5k",
            "expected an env step, a number ≥ 0 (e.g. 25000)",
        ),
        (
            "--at",
            "-1000",
            "expected an env step, a number ≥ 0 (e.g. 25000)",
        ),
        (
            "--thresholds",
            "nan",
            "expected a return, a finite number (e.g. 1000)",
        ),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
            .args(["plot", exp.to_str().unwrap(), &format!("{flag}={value}")])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{flag} {value}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(&format!("invalid value '{value}' for '{flag} <")),
            "{err}"
        );
        assert!(err.contains(why), "{err}");
    }
}

/// `dembpo plot ARGS`, which must be refused (exit 2): its stderr, trimmed.
fn refused(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .arg("plot")
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).trim().to_string();
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    err
}

#[test]
fn plot_bad_input() {
    let empty = tmp("empty");
    assert_eq!(
        refused(&[empty.to_str().unwrap()]),
        format!(
            "error: no runs found under {} (a run folder holds eval.csv)",
            empty.display()
        )
    );
    assert_eq!(
        refused(&["/nonexistent/dir"]),
        "error: cannot read /nonexistent/dir: no such folder"
    );
    // a run's eval.csv given instead of its folder
    let file = empty.join("eval.csv");
    std::fs::write(&file, "step,eval/return\n").unwrap();
    assert_eq!(
        refused(&[file.to_str().unwrap()]),
        format!(
            "error: cannot read {}: a file, not a folder: give the run folder that holds it",
            file.display()
        )
    );
    let err = refused(&[empty.to_str().unwrap(), "--reference", "inf"]);
    assert!(err.contains("expected a return, a finite number"), "{err}");
}

#[test]
fn until_common_compares_at_equal_steps() {
    let exp = tmp("until");
    write_run_to(&exp.join("dembpo").join("seed0"), 100.0, 10);
    write_run_to(&exp.join("mbpo").join("seed0"), 80.0, 6);
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(["plot", exp.to_str().unwrap(), "--until", "common"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("curves cut at step 6000"));
    let table = std::fs::read_to_string(exp.join("results.md")).unwrap();
    // dembpo's return at 6000 steps (600), not at its last evaluation (1000).
    assert!(table.contains("| dembpo | 1 | 600.0 ± 0.0 |"), "{table}");
    assert!(table.contains("| mbpo | 1 | 480.0 ± 0.0 |"), "{table}");

    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(["plot", exp.to_str().unwrap(), "--until", "soon"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("'soon' is neither an env step (a whole number) nor 'common'"),
        "{err}"
    );
}

/// The font ships with the binary: with no system font reachable (HOME and XDG paths pointed
/// at an empty folder, no DEMBPO_FONT) the picture is still drawn; a DEMBPO_FONT that is not a
/// font is one line and exit code 2.
#[test]
fn plots_need_no_system_font_and_a_bad_font_override_is_refused() {
    let exp = tmp("font");
    write_run(&exp.join("dembpo").join("seed0"), 100.0);
    let empty = tmp("font-empty");
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(["plot", exp.to_str().unwrap()])
        .env_remove("DEMBPO_FONT")
        .env("HOME", &empty)
        .env("XDG_DATA_DIRS", &empty)
        .env("XDG_DATA_HOME", &empty)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(png_size(&exp.join("curves.png")), (1000, 640));

    let not_a_font = empty.join("not-a-font.ttf");
    std::fs::write(&not_a_font, b"plain text").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args(["plot", exp.to_str().unwrap()])
        .env("DEMBPO_FONT", &not_a_font)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("is not a TrueType font") && err.lines().count() == 1,
        "{err}"
    );
    // the table was written before the picture was tried
    assert!(exp.join("results.md").is_file());
}

/// A published curve is drawn and quoted at the `--at` steps where it has a point, each
/// variant's mean beside it, placed against its band; a value without a label and a file that
/// is not a curve are refused with one line and exit code 2.
#[test]
fn published_curves_are_quoted_and_checked() {
    let exp = two_variants("published");
    let paper = exp.join("paper.csv");
    std::fs::write(
        &paper,
        "step,mean,low,high\n5000,450,300,600\n20000,900,700,1100\n",
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_dembpo"))
        .args([
            "plot",
            exp.to_str().unwrap(),
            "--at",
            "5000,8000",
            "--published",
        ])
        .arg(format!("their paper={}", paper.display()))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(png_size(&exp.join("curves.png")), (1000, 640));
    let table = std::fs::read_to_string(exp.join("results.md")).unwrap();
    assert!(
        table.contains(
            "| published curve | step | return | band (as published) | dembpo: mean | mbpo: mean |\n\
             |---|---:|---:|---:|---:|---:|\n\
             | their paper | 5000 | 450 | 300 – 600 | 502.5 (in band) | 402.5 (in band) |\n\
             | their paper | 8000 | — | — | 804.0 | 644.0 |\n"
        ),
        "{table}"
    );

    let err = refused(&[
        exp.to_str().unwrap(),
        "--published",
        paper.to_str().unwrap(),
    ]);
    assert!(err.contains("expected LABEL=FILE"), "{err}");

    let bad = exp.join("bad.csv");
    std::fs::write(&bad, "step,return\n5000,450\n20000,900\n").unwrap();
    let published = format!("paper={}", bad.display());
    assert_eq!(
        refused(&[exp.to_str().unwrap(), "--published", &published]),
        format!(
            "error: {}: a published curve needs the columns step,mean,low,high; 'mean' is missing",
            bad.display()
        )
    );
    let err = refused(&[
        exp.to_str().unwrap(),
        "--published",
        "paper=/nonexistent/p.csv",
    ]);
    assert!(err.contains("cannot read /nonexistent/p.csv"), "{err}");
}
