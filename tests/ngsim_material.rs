//! The NGSIM material the repository ships (`scenarios/ngsim_macro_summary.csv`, the summary
//! `calibrate` compares with when the full field is absent) against the real field: always
//! against the committed excerpt (`tests/fixtures/shared/ngsim`, the field's first 72 columns),
//! and against the full field where `$MPCFORMER_SHARED/ngsim` or `../shared/ngsim` holds it.

mod common;

use std::path::Path;
use std::process::Command;

use mpcformer::traffic::calibration::{NgsimFields, Targets};
use mpcformer::traffic::field::FieldSummary;
use mpcformer::traffic::{us101_world_file, World};

fn targets() -> Targets {
    Targets::load(&World::load(&us101_world_file()).unwrap().targets_file).unwrap()
}

fn shipped_summary(t: &Targets) -> FieldSummary {
    FieldSummary::from_csv(&std::fs::read_to_string(&t.macro_field.summary_file).unwrap()).unwrap()
}

fn ngsim_summary(dir: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mpcformer")).args(["ngsim-summary", "--check", "--ngsim"]).arg(dir).output().unwrap()
}

#[test]
fn the_shipped_summary_is_the_summary_of_the_excerpt_where_they_overlap() {
    let t = targets();
    let shipped = shipped_summary(&t);
    assert_eq!((shipped.rows, shipped.columns.len()), (104, 540), "NGSIM's 104 x 540 cells");
    let excerpt = NgsimFields::load(&t.macro_field, &common::fixture_shared().join("ngsim")).unwrap().summary();
    assert_eq!((excerpt.rows, excerpt.columns.len()), (104, 72));
    // A column's summary depends on that column alone: the excerpt's 72 columns are the shipped
    // file's first 72, bit for bit.
    assert_eq!(excerpt.columns[..], shipped.columns[..72]);
    // `ngsim-summary --check` on the excerpt sees that it is not the whole field, and writes nothing.
    let before = std::fs::read(&t.macro_field.summary_file).unwrap();
    let out = ngsim_summary(&common::fixture_shared().join("ngsim"));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success() && text.contains("DIFFERS") && text.contains("104 rows x 72 columns"), "{text}");
    assert_eq!(std::fs::read(&t.macro_field.summary_file).unwrap(), before);
}

#[test]
fn the_shipped_summary_is_the_summary_of_the_full_field() {
    let t = targets();
    let test = "the_shipped_summary_is_the_summary_of_the_full_field";
    let Some(dir) = common::full_ngsim(&t.macro_field.velocity_file, test, "the_shipped_summary_is_the_summary_of_the_excerpt_where_they_overlap")
    else {
        return;
    };
    assert_eq!(NgsimFields::load(&t.macro_field, &dir).unwrap().summary(), shipped_summary(&t));
    let out = ngsim_summary(&dir);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("up to date") && text.contains("104 rows x 540 columns"), "{text}");
}

#[test]
fn a_missing_or_broken_field_is_named() {
    let t = targets();
    let empty = tempfile::tempdir().unwrap();
    let out = ngsim_summary(empty.path());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("velocity_ftps.txt") && err.contains("scripts/get_ngsim"), "{err}");
    // A velocity file of another shape than the flow file: the file and the shapes are named.
    let dir = tempfile::tempdir().unwrap();
    let macro_dir = dir.path().join("us101_macro");
    std::fs::create_dir_all(&macro_dir).unwrap();
    for f in ["velocity_ftps.txt", "flow_vehps.txt", "density_vehpft.txt"] {
        let text = std::fs::read_to_string(common::fixture_shared().join("ngsim/us101_macro").join(f)).unwrap();
        let text = if f == "flow_vehps.txt" { text.lines().skip(1).map(|l| format!("{l}\n")).collect() } else { text };
        std::fs::write(macro_dir.join(f), text).unwrap();
    }
    let e = NgsimFields::load(&t.macro_field, dir.path()).unwrap_err().to_string();
    assert!(e.contains("flow_vehps.txt") && e.contains("(103, 72)") && e.contains("(104, 72)"), "{e}");
}
