//! The `attitude` binary's command line and start-up refusals (it needs no rig for these).
//! Also makes `cargo test` build the binary, which the end-to-end tests (`tests/`) run.
//!
//! Truth: the exit codes of `node::exit` and the role-file rules of `node::config`.

use std::process::Command;

fn attitude() -> Command {
    Command::new(env!("CARGO_BIN_EXE_attitude"))
}

#[test]
fn help_names_the_common_lockstep_flags() {
    let out = attitude().arg("--help").output().expect("attitude --help");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--prefix",
        "--config",
        "--run-id",
        "--cpu",
        "--start-timeout-s",
    ] {
        assert!(text.contains(flag), "{flag} missing from:\n{text}");
    }
}

#[test]
fn a_role_file_without_its_section_is_refused_with_the_file_and_section_named() {
    let dir = std::env::temp_dir().join(format!("attitude-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("roles.toml");
    std::fs::write(
        &file,
        "[run]\ncontrol_period_s = 1.0\nstop_t_s = 10.0\nrecord_every_ticks = 1\n\
         mu_m3_s2 = 3.986004e14\nr_geo_m = 42164169.6\nrun_dir = \"/nonexistent\"\n",
    )
    .expect("role file");
    let out = attitude()
        .args(["--prefix", "attcli_", "--config"])
        .arg(&file)
        .output()
        .expect("attitude");
    let msg = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "refused (exit 4): {msg}");
    assert!(
        msg.contains("roles.toml") && msg.contains("[attitude]"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unknown_flag_is_a_usage_error() {
    let out = attitude().arg("--no-such-flag").output().expect("attitude");
    assert_eq!(out.status.code(), Some(2));
}
