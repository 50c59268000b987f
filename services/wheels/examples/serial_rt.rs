//! Serial backend figures (issue 7, "Must show"): `SerialWheels` against `wheel-sim --pty`.
//!
//! ```text
//! cargo build --release -p wheels --bin wheel-sim --example serial_rt
//! target/release/examples/serial_rt [--sim target/release/wheel-sim] [--seconds 60] [--rate-hz 10]
//! ```
//!
//! 1. latency: 2000 back-to-back ticks (6 exchanges each) — serial round trip and tick cost;
//! 2. real time: `--seconds` at `--rate-hz` paced by `timing::Pacer` (absolute deadlines),
//!    the same request sequence to the serial wheels and to the in-process `RealisticWheels`:
//!    differences of applied body torque and wheel momentum, deadline figures;
//! 3. faults: corrupted (5 %) and dropped (5 %) replies, a silent wheel, an unplug/replug.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use timing::{
    Clock, LoopStats, LoopStatsConfig, MonotonicClock, OverrunPolicy, Pacer, TimingReport,
};
use wheels::driver::{SerialConfig, SerialStats, SerialWheels};
use wheels::{RealisticConfig, RealisticWheels, WheelModel, FAULT_DRIVER_OFFLINE, FAULT_NO_REPLY};

struct SimProc {
    child: Child,
    device: PathBuf,
}

impl SimProc {
    fn start(sim: &PathBuf, args: &[&str]) -> anyhow::Result<Self> {
        let mut child = Command::new(sim)
            .arg("--pty")
            .arg("--exit-on-stdin-close")
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()?;
        let out = child
            .stdout
            .take()
            .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
        let mut lines = BufReader::new(out).lines();
        let first = lines
            .next()
            .ok_or_else(|| anyhow::anyhow!("wheel-sim said nothing"))??;
        let mut device = PathBuf::from(first.trim_start_matches("PTY "));
        if args.contains(&"--link") {
            let l = lines
                .next()
                .ok_or_else(|| anyhow::anyhow!("no LINK line"))??;
            device = PathBuf::from(l.trim_start_matches("LINK "));
        }
        // Keep draining stdout so the simulator never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        Ok(Self { child, device })
    }
}

impl Drop for SimProc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The request sequence (N m, body axes) of the tests: beyond the clip on x, through zero on
/// y, a ramp with deadband visits on z.
fn request(k: u64, dt_s: f64) -> [f64; 3] {
    let t = k as f64 * dt_s;
    [
        0.25 * (std::f64::consts::TAU * t / 7.0).sin(),
        0.05 * (std::f64::consts::TAU * t / 3.0).cos() + 0.01,
        if k % 50 < 5 {
            3e-6
        } else {
            0.02 * (t / 10.0) - 0.05
        },
    ]
}

fn line(name: &str, st: &SerialStats) {
    println!(
        "{name}: ticks {} exchanges {} replies {} timeouts {} retries {} crc_errors {} framing_errors {} unexpected {} \
         disconnects {} reconnects {} faulted_ticks {} offline_ticks {} catch_ups {}; round trip p50 {:.1} µs p99 {:.1} µs max {:.1} µs; \
         tick p50 {:.1} µs p99 {:.1} µs max {:.1} µs",
        st.ticks, st.exchanges, st.replies, st.timeouts, st.retries, st.crc_errors, st.framing_errors,
        st.unexpected_frames, st.disconnects, st.reconnects, st.faulted_ticks, st.offline_ticks, st.catch_ups,
        st.round_trip_us.p50, st.round_trip_us.p99, st.round_trip_us.max, st.tick_us.p50, st.tick_us.p99, st.tick_us.max
    );
}

fn main() -> anyhow::Result<()> {
    let mut sim = std::env::current_exe()?
        .parent()
        .and_then(|p| p.parent())
        .map(|p| p.join("wheel-sim"))
        .unwrap_or_else(|| PathBuf::from("wheel-sim"));
    let (mut seconds, mut rate_hz) = (60.0f64, 10.0f64);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let v = args
            .next()
            .ok_or_else(|| anyhow::anyhow!("{a} needs a value"))?;
        match a.as_str() {
            "--sim" => sim = PathBuf::from(v),
            "--seconds" => seconds = v.parse()?,
            "--rate-hz" => rate_hz = v.parse()?,
            _ => anyhow::bail!("unknown flag {a}"),
        }
    }
    let baud = 460_800;
    let cfg = SerialConfig::default();

    // 1. Latency, back to back.
    {
        let p = SimProc::start(&sim, &[])?;
        let mut hw = SerialWheels::open(&p.device, baud, cfg)?;
        for k in 0..2000 {
            hw.step(0.1, request(k, 0.1));
        }
        line("latency (2000 back-to-back ticks)", &hw.stats());
    }

    // 2. Real-time segment vs the in-process model.
    {
        let p = SimProc::start(&sim, &[])?;
        let mut hw = SerialWheels::open(&p.device, baud, cfg)?;
        let mut model = RealisticWheels::new(RealisticConfig::default())?;
        let clock = MonotonicClock::new()?;
        let dt = 1.0 / rate_hz;
        let period_ns = (1e9 / rate_hz).round() as u64;
        let mut pacer = Pacer::starting_now(&clock, period_ns, OverrunPolicy::KeepGrid)?;
        let mut stats = LoopStats::new(&LoopStatsConfig::default(), period_ns, clock.now_ns())?;
        let ticks = (seconds * rate_hz).round() as u64;
        let (mut max_dm, mut max_dh, mut sum_dm2) = (0.0f64, 0.0f64, 0.0f64);
        let (mut int_hw, mut int_model) = ([0.0f64; 3], [0.0f64; 3]);
        let mut faulted = 0;
        for k in 0..ticks {
            let tick = pacer.wait(&clock)?;
            stats.record_tick(&tick);
            let m = request(k, dt);
            let a = hw.step(dt, m);
            let b = model.step(dt, m);
            stats.record_compute_ns(clock.now_ns().saturating_sub(tick.woke_ns));
            if a.fault_bits != 0 {
                faulted += 1;
            }
            for i in 0..3 {
                let dm = (a.torque_b_nm[i] - b.torque_b_nm[i]).abs();
                max_dm = max_dm.max(dm);
                sum_dm2 += dm * dm;
                max_dh = max_dh.max((a.wheel_momentum_nms[i] - b.wheel_momentum_nms[i]).abs());
                int_hw[i] += a.torque_b_nm[i] * dt;
                int_model[i] += b.torque_b_nm[i] * dt;
            }
        }
        let rms = (sum_dm2 / (3 * ticks) as f64).sqrt();
        let dimp: Vec<String> = (0..3)
            .map(|i| format!("{:.3e}", int_hw[i] - int_model[i]))
            .collect();
        println!(
            "real time {seconds} s at {rate_hz} Hz ({ticks} ticks): applied torque serial − in-process: max {max_dm:.3e} N m, rms {rms:.3e} N m; \
             wheel momentum: max |Δh| {max_dh:.3e} N m s; body angular impulse Δ∫M dt per axis [{}] N m s; faulted ticks {faulted}",
            dimp.join(", ")
        );
        line("real-time serial", &hw.stats());
        println!("{}", TimingReport::from_stats(&stats, &[]).text_table());
    }

    // 3. Faults.
    for (name, args, cfg) in [
        (
            "corrupt 5 % of replies",
            vec!["--corrupt-rate", "0.05", "--seed", "3"],
            cfg,
        ),
        (
            "drop 5 % of replies",
            vec!["--drop-rate", "0.05", "--seed", "4"],
            cfg,
        ),
        (
            "wheel y silent after 100 ticks",
            vec!["--silent-after", "100", "--silent-axis", "y"],
            cfg,
        ),
    ] {
        let p = SimProc::start(&sim, &args)?;
        let mut hw = SerialWheels::open(&p.device, baud, cfg)?;
        let mut first_flag = None;
        for k in 0..300 {
            let out = hw.step(0.1, request(k, 0.1));
            if first_flag.is_none()
                && out.fault_bits & FAULT_NO_REPLY.iter().fold(0, |a, b| a | b) != 0
            {
                first_flag = Some(k);
            }
        }
        line(
            &format!("{name} (300 ticks; first no-reply flag at tick {first_flag:?})"),
            &hw.stats(),
        );
    }
    {
        let link = std::env::temp_dir().join(format!("serial-rt-{}", std::process::id()));
        let ls = link.to_string_lossy().into_owned();
        let p = SimProc::start(
            &sim,
            &[
                "--link",
                &ls,
                "--unplug-after",
                "50",
                "--replug-after",
                "500",
            ],
        )?;
        let mut hw = SerialWheels::open(&p.device, baud, cfg)?;
        let (mut offline, mut k) = (0, 0u64);
        let clock = MonotonicClock::new()?;
        let mut pacer = Pacer::starting_now(&clock, 20_000_000, OverrunPolicy::KeepGrid)?;
        while k < 200 {
            pacer.wait(&clock)?;
            if hw.step(0.02, request(k, 0.02)).fault_bits & FAULT_DRIVER_OFFLINE != 0 {
                offline += 1;
            }
            k += 1;
        }
        line(
            &format!("unplug after 50 ticks, replug after 500 ms (50 Hz; {offline} offline ticks)"),
            &hw.stats(),
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}
