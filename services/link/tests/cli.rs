//! The `hil-link` binary itself (its integration test also makes `cargo test` build it for
//! the end-to-end tests of `tests/tests/remote.rs`): a plain Zenoh round trip against its
//! own echo process over 127.0.0.1, and the refusal of a bad endpoint.

use std::process::Command;

fn hil_link() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hil-link"))
}

#[test]
fn ping_times_round_trips_of_the_given_size_against_its_echo_process() {
    let out = hil_link()
        .args(["ping", "--json", "--count", "300", "--size", "272"])
        .output()
        .expect("hil-link ping");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["size"], 272);
    assert_eq!(v["rtt_us"]["count"], 300);
    let (p50, p99) = (
        v["rtt_us"]["p50"].as_f64().expect("p50"),
        v["rtt_us"]["p99"].as_f64().expect("p99"),
    );
    assert!(p50 > 0.0 && p99 >= p50, "{v}");
    println!("zenoh round trip, 272 B: p50 {p50} us, p99 {p99} us");
}

#[test]
fn a_non_tcp_endpoint_is_refused_in_one_line_naming_it() {
    let out = hil_link()
        .args(["echo", "--listen", "udp/127.0.0.1:7447", "--for-s", "1"])
        .output()
        .expect("hil-link echo");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("udp/127.0.0.1:7447") && err.contains("tcp/HOST:PORT"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// The tunnel's yardstick refuses a tunnel CLI that is not there, in one line naming the
/// path (usage, exit 2), and a polling period out of range.
#[test]
fn tunnel_ping_refuses_a_missing_tunnel_and_a_bad_poll_naming_them() {
    let out = hil_link()
        .args([
            "tunnel-ping",
            "--tunnel",
            "/nonexistent/iox2-link-tunnel-zenoh",
        ])
        .output()
        .expect("hil-link tunnel-ping");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--tunnel /nonexistent/iox2-link-tunnel-zenoh: no such file"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let out = hil_link()
        .args(["tunnel-ping", "--poll-ms", "0"])
        .output()
        .expect("hil-link tunnel-ping");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--poll-ms"));
}
