//! Logging of a rig process: one `tracing` subscriber writing one line per event to
//! stderr, and iceoryx2's own log routed into it with its bursts collapsed.
//!
//! [`init`] is called first thing in `main`. The filter is, in this order of precedence:
//! the `--log-level` value (an `EnvFilter` directive list such as `debug` or
//! `rig=debug,iceoryx2=info`), `RUST_LOG`, or the default [`default_filter`]: `info` for
//! the workspace's own crates (what the tools always printed on stderr) and `warn` for the
//! rest, iceoryx2 included (`IOX2_LOG_LEVEL`, when set, gives iceoryx2's level instead).
//!
//! A line is `LEVEL message key=value…`, coloured only when stderr is a terminal.
//!
//! iceoryx2 messages become events of target `iceoryx2` with the process's name:
//! `WARN plant: iceoryx2: <message> origin=<origin>`, where the origin is the object
//! iceoryx2 names, shortened to its type when its debug text is long (a notifier's runs to
//! kilobytes). The same message from the same kind of origin at the same level is shown
//! once per [`BURST_WINDOW`]; the repeats are counted and reported as one line when the
//! window has passed and the message comes again, on [`flush`], or at the latest when the
//! process exits: `WARN plant: iceoryx2: 312 × "Unable to send notifier_dropped_event …"
//! (suppressed) origin=Notifier`.

use std::fmt::Write as _;
use std::io::IsTerminal;
use std::sync::{Mutex, Once, OnceLock};
use std::time::{Duration, Instant};

use iceoryx2::prelude::LogLevel;
use tracing::Level;
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::EnvFilter;

/// The `tracing` target of iceoryx2's messages.
pub const ICEORYX2_TARGET: &str = "iceoryx2";

/// How long repeats of one iceoryx2 message are counted instead of shown.
pub const BURST_WINDOW: Duration = Duration::from_secs(5);

/// Different messages tracked at once; past that the oldest one's count is reported early.
const MAX_BURSTS: usize = 64;

/// An origin's debug text longer than this is shortened to its leading type name.
const MAX_ORIGIN_CHARS: usize = 120;

/// Library crates of the workspace, shown at `info` by default.
const WORKSPACE_TARGETS: [&str; 11] = [
    "rig",
    "link",
    "node",
    "plant",
    "guidance",
    "attitude",
    "wheels",
    "frames",
    "timing",
    "ipc_types",
    "wheel_sim",
];

/// The process name iceoryx2 lines carry (set by [`init`]).
static BINARY: OnceLock<String> = OnceLock::new();

/// Whether the filter was chosen by the user (`--log-level` or `RUST_LOG`).
static USER_FILTER: OnceLock<bool> = OnceLock::new();

/// The iceoryx2 forwarder (one per process; iceoryx2 takes the first logger set).
static FORWARDER: Forwarder = Forwarder {
    bursts: Mutex::new(Bursts::new()),
};

/// Sets up logging for the process `binary` (e.g. `rig`, `plant`): the stderr subscriber
/// with the filter `level` (`--log-level`), else `RUST_LOG`, else [`default_filter`];
/// iceoryx2's log routed through it. A filter that does not parse is named on stderr and
/// the default is used. Call it once, before any iceoryx2 object exists; later calls do
/// nothing.
pub fn init(binary: &str, level: Option<&str>) {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = BINARY.set(binary.to_string());
        let from_env = std::env::var("RUST_LOG")
            .ok()
            .filter(|s| !s.trim().is_empty());
        let (chosen, what) = match (level, from_env) {
            (Some(l), _) => (Some(l.to_string()), "--log-level"),
            (None, Some(e)) => (Some(e), "RUST_LOG"),
            (None, None) => (None, ""),
        };
        let filter = match chosen.as_deref().map(parse_filter) {
            Some(Ok(f)) => {
                let _ = USER_FILTER.set(true);
                f
            }
            Some(Err(e)) => {
                eprintln!("{binary}: {what}: {e}; using the default filter");
                EnvFilter::new(default_filter(binary))
            }
            None => EnvFilter::new(default_filter(binary)),
        };
        let ansi = std::io::stderr().is_terminal();
        let subscriber = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(ansi)
            .event_format(Line)
            .finish();
        // Another subscriber already set (a test harness, say) keeps its place.
        let _ = tracing::subscriber::set_global_default(subscriber);
        if std::env::var_os("IOX2_LOG_LEVEL").is_some() {
            iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Warn);
        } else {
            iceoryx2::prelude::set_log_level(most_verbose_iceoryx2_level());
        }
        iceoryx2::prelude::set_logger(&FORWARDER);
        // SAFETY: registers a plain `extern "C" fn()` with atexit(3).
        unsafe { libc::atexit(flush_at_exit) };
    });
}

/// Checks a `--log-level` value (for the command-line parser): an `EnvFilter` directive
/// list.
pub fn check_filter(s: &str) -> Result<String, String> {
    parse_filter(s).map(|_| s.to_string())
}

fn parse_filter(s: &str) -> Result<EnvFilter, String> {
    EnvFilter::builder()
        .parse(s)
        .map_err(|e| format!("`{s}` is not a log filter ({e})"))
}

/// The default filter of process `binary`: `warn`, and `info` for the workspace's crates
/// and the binary itself; with `IOX2_LOG_LEVEL` set, iceoryx2 at that level.
pub fn default_filter(binary: &str) -> String {
    let own = binary.replace('-', "_");
    let mut s = String::from("warn");
    for t in WORKSPACE_TARGETS
        .iter()
        .copied()
        .chain((!WORKSPACE_TARGETS.contains(&own.as_str())).then_some(own.as_str()))
    {
        let _ = write!(s, ",{t}=info");
    }
    if let Some(l) = std::env::var("IOX2_LOG_LEVEL")
        .ok()
        .and_then(|v| iceoryx2_level_name(&v))
    {
        let _ = write!(s, ",{ICEORYX2_TARGET}={l}");
    }
    s
}

/// `IOX2_LOG_LEVEL`'s value as a `tracing` level name (`fatal` is `error`).
fn iceoryx2_level_name(v: &str) -> Option<&'static str> {
    Some(match v.trim().to_ascii_lowercase().as_str() {
        "trace" => "trace",
        "debug" => "debug",
        "info" => "info",
        "warn" => "warn",
        "error" | "fatal" => "error",
        _ => return None,
    })
}

/// Sets iceoryx2's own level to `level`, unless the user chose one: `IOX2_LOG_LEVEL`
/// (that level), or a `--log-level` / `RUST_LOG` filter (the level the filter gives
/// target `iceoryx2`). The rig uses it to keep iceoryx2's cleanup warnings out of a run's
/// output.
pub fn set_iceoryx2_level_from_env_or(level: LogLevel) {
    if std::env::var_os("IOX2_LOG_LEVEL").is_some() {
        iceoryx2::prelude::set_log_level_from_env_or(level);
    } else if USER_FILTER.get() != Some(&true) {
        iceoryx2::prelude::set_log_level(level);
    }
}

/// The most verbose level the installed filter lets through for target `iceoryx2`.
fn most_verbose_iceoryx2_level() -> LogLevel {
    if tracing::enabled!(target: ICEORYX2_TARGET, Level::TRACE) {
        LogLevel::Trace
    } else if tracing::enabled!(target: ICEORYX2_TARGET, Level::DEBUG) {
        LogLevel::Debug
    } else if tracing::enabled!(target: ICEORYX2_TARGET, Level::INFO) {
        LogLevel::Info
    } else if tracing::enabled!(target: ICEORYX2_TARGET, Level::WARN) {
        LogLevel::Warn
    } else if tracing::enabled!(target: ICEORYX2_TARGET, Level::ERROR) {
        LogLevel::Error
    } else {
        LogLevel::Fatal
    }
}

/// Reports now every count of suppressed iceoryx2 repeats (the process calls it, e.g.,
/// before it exits; the exit itself does it too).
pub fn flush() {
    let due = match FORWARDER.bursts.lock() {
        Ok(mut b) => b.take_all(),
        Err(_) => return,
    };
    for s in due {
        s.emit();
    }
}

/// At exit the thread-local state `tracing` formats with may be gone: the pending counts
/// are written straight to stderr, in the subscriber's format (without colour).
extern "C" fn flush_at_exit() {
    let due = match FORWARDER.bursts.try_lock() {
        Ok(mut b) => b.take_all(),
        Err(_) => return,
    };
    let mut text = String::new();
    for s in due {
        text.push_str(&s.plain_line());
        text.push('\n');
    }
    let mut bytes = text.as_bytes();
    while !bytes.is_empty() {
        // SAFETY: write(2) of a live buffer to stderr.
        let n = unsafe { libc::write(2, bytes.as_ptr().cast(), bytes.len()) };
        if n <= 0 {
            break;
        }
        bytes = &bytes[n as usize..];
    }
}

/// Writes `line` and a newline to stderr in one `write(2)`, so the lines of processes that
/// share a terminal or a pipe never interleave (two roles on two CPUs fault in the same
/// millisecond; `eprintln!` writes a line in pieces). For the one-line user-facing errors
/// and fault lines, not for the per-tick path (it allocates).
pub fn stderr_line(line: std::fmt::Arguments<'_>) {
    use std::io::Write;
    let mut text = line.to_string();
    text.push('\n');
    let _ = std::io::stderr().lock().write_all(text.as_bytes());
}

/// One line per event: `LEVEL message key=value…`.
struct Line;

impl<S, N> FormatEvent<S, N> for Line
where
    S: tracing::Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        let level = *event.metadata().level();
        if writer.has_ansi_escapes() {
            let colour = match level {
                Level::ERROR => "31",
                Level::WARN => "33",
                Level::INFO => "32",
                Level::DEBUG => "34",
                Level::TRACE => "35",
            };
            write!(writer, "\x1b[{colour}m{level}\x1b[0m ")?;
        } else {
            write!(writer, "{level} ")?;
        }
        ctx.format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// `tracing`'s level of an iceoryx2 level (`Fatal` is `ERROR`).
fn tracing_level(l: LogLevel) -> Level {
    match l {
        LogLevel::Trace => Level::TRACE,
        LogLevel::Debug => Level::DEBUG,
        LogLevel::Info => Level::INFO,
        LogLevel::Warn => Level::WARN,
        LogLevel::Error | LogLevel::Fatal => Level::ERROR,
    }
}

/// True when an iceoryx2 event at `level` would be shown.
fn enabled(level: Level) -> bool {
    match level {
        Level::TRACE => tracing::enabled!(target: ICEORYX2_TARGET, Level::TRACE),
        Level::DEBUG => tracing::enabled!(target: ICEORYX2_TARGET, Level::DEBUG),
        Level::INFO => tracing::enabled!(target: ICEORYX2_TARGET, Level::INFO),
        Level::WARN => tracing::enabled!(target: ICEORYX2_TARGET, Level::WARN),
        Level::ERROR => tracing::enabled!(target: ICEORYX2_TARGET, Level::ERROR),
    }
}

/// An event of target `iceoryx2` at a level known at run time.
macro_rules! iceoryx2_event {
    ($level:expr, $($rest:tt)+) => {
        match $level {
            Level::TRACE => tracing::trace!(target: ICEORYX2_TARGET, $($rest)+),
            Level::DEBUG => tracing::debug!(target: ICEORYX2_TARGET, $($rest)+),
            Level::INFO => tracing::info!(target: ICEORYX2_TARGET, $($rest)+),
            Level::WARN => tracing::warn!(target: ICEORYX2_TARGET, $($rest)+),
            Level::ERROR => tracing::error!(target: ICEORYX2_TARGET, $($rest)+),
        }
    };
}

fn binary() -> &'static str {
    BINARY.get().map_or("?", String::as_str)
}

/// What iceoryx2 names as a message's origin, short: a quoted name without its quotes,
/// a long debug text cut to its leading type name.
fn origin_kind(origin: &str) -> String {
    let o = origin.trim();
    let o = o
        .strip_prefix('"')
        .and_then(|s| s.strip_suffix('"'))
        .unwrap_or(o);
    if o.chars().count() <= MAX_ORIGIN_CHARS {
        return o.to_string();
    }
    let head: String = o
        .chars()
        .take_while(|c| !matches!(c, '{' | '(' | '[' | ' ' | '\n'))
        .take(MAX_ORIGIN_CHARS)
        .collect();
    if head.is_empty() {
        o.chars().take(MAX_ORIGIN_CHARS).collect::<String>() + "…"
    } else {
        head
    }
}

/// The forwarder iceoryx2 logs into.
struct Forwarder {
    bursts: Mutex<Bursts>,
}

impl iceoryx2_log::Log for Forwarder {
    fn log(
        &self,
        log_level: LogLevel,
        origin: std::fmt::Arguments,
        formatted_message: std::fmt::Arguments,
    ) {
        let level = tracing_level(log_level);
        if !enabled(level) {
            return;
        }
        let origin = origin_kind(&origin.to_string());
        let message = formatted_message.to_string();
        let (show, due) = match self.bursts.lock() {
            Ok(mut b) => b.note(level, &origin, &message, Instant::now()),
            Err(_) => (true, Vec::new()),
        };
        for s in due {
            s.emit();
        }
        if show {
            if origin.is_empty() {
                iceoryx2_event!(level, "{}: iceoryx2: {message}", binary());
            } else {
                iceoryx2_event!(level, origin = %origin, "{}: iceoryx2: {message}", binary());
            }
        }
    }
}

/// A message being counted.
#[derive(Debug, Clone, PartialEq)]
struct Burst {
    level: Level,
    origin: String,
    message: String,
    /// When it was shown.
    since: Instant,
    /// Repeats since then.
    repeats: u64,
}

/// The repeats of one message, to report.
#[derive(Debug, Clone, PartialEq)]
struct Suppressed {
    level: Level,
    origin: String,
    message: String,
    repeats: u64,
}

impl Suppressed {
    fn text(&self) -> String {
        format!(
            "{}: iceoryx2: {} × {:?} (suppressed)",
            binary(),
            self.repeats,
            self.message
        )
    }

    /// Through the subscriber.
    fn emit(&self) {
        let text = self.text();
        if self.origin.is_empty() {
            iceoryx2_event!(self.level, "{text}");
        } else {
            iceoryx2_event!(self.level, origin = %self.origin, "{text}");
        }
    }

    /// The line the subscriber would print, without colour.
    fn plain_line(&self) -> String {
        let mut s = format!("{} {}", self.level, self.text());
        if !self.origin.is_empty() {
            let _ = write!(s, " origin={}", self.origin);
        }
        s
    }
}

/// The messages seen within their window.
#[derive(Debug)]
struct Bursts {
    open: Vec<Burst>,
}

impl Bursts {
    const fn new() -> Self {
        Self { open: Vec::new() }
    }

    /// Notes one message at `now`: returns whether to show it (the first of its window)
    /// and the counts of windows that have ended.
    fn note(
        &mut self,
        level: Level,
        origin: &str,
        message: &str,
        now: Instant,
    ) -> (bool, Vec<Suppressed>) {
        let mut due = Vec::new();
        self.open.retain(|b| {
            let ended = now.saturating_duration_since(b.since) >= BURST_WINDOW;
            if ended && b.repeats > 0 {
                due.push(b.suppressed());
            }
            !ended
        });
        if let Some(b) = self
            .open
            .iter_mut()
            .find(|b| b.level == level && b.origin == origin && b.message == message)
        {
            b.repeats += 1;
            return (false, due);
        }
        if self.open.len() >= MAX_BURSTS {
            let b = self.open.remove(0);
            if b.repeats > 0 {
                due.push(b.suppressed());
            }
        }
        self.open.push(Burst {
            level,
            origin: origin.to_string(),
            message: message.to_string(),
            since: now,
            repeats: 0,
        });
        (true, due)
    }

    /// Every pending count; the windows start afresh.
    fn take_all(&mut self) -> Vec<Suppressed> {
        std::mem::take(&mut self.open)
            .into_iter()
            .filter(|b| b.repeats > 0)
            .map(|b| b.suppressed())
            .collect()
    }
}

impl Burst {
    fn suppressed(&self) -> Suppressed {
        Suppressed {
            level: self.level,
            origin: self.origin.clone(),
            message: self.message.clone(),
            repeats: self.repeats,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2_log::Log as _;
    use std::sync::Arc;

    const MSG: &str =
        "Unable to send notifier_dropped_event EventId { value: 2 } due to (MissedDeadline).";

    #[test]
    fn a_burst_is_one_line_and_one_count() {
        let mut b = Bursts::new();
        let t0 = Instant::now();
        let (show, due) = b.note(Level::WARN, "Notifier", MSG, t0);
        assert!(show && due.is_empty());
        for k in 1..=312 {
            let (show, due) = b.note(Level::WARN, "Notifier", MSG, t0 + Duration::from_millis(k));
            assert!(!show && due.is_empty());
        }
        // Another message, another level: shown, counted apart.
        assert!(b.note(Level::ERROR, "Notifier", MSG, t0).0);
        assert!(b.note(Level::WARN, "Listener", MSG, t0).0);
        let all = b.take_all();
        assert_eq!(all.len(), 1, "{all:?}");
        assert_eq!(all[0].repeats, 312);
        assert!(b.open.is_empty());
    }

    #[test]
    fn the_count_is_reported_when_the_window_has_passed() {
        let mut b = Bursts::new();
        let t0 = Instant::now();
        b.note(Level::WARN, "Notifier", MSG, t0);
        b.note(Level::WARN, "Notifier", MSG, t0 + Duration::from_secs(1));
        let later = t0 + BURST_WINDOW + Duration::from_millis(1);
        let (show, due) = b.note(Level::WARN, "Notifier", MSG, later);
        assert!(show, "a new window shows the message again");
        assert_eq!(due.len(), 1);
        assert_eq!(due[0].repeats, 1);
        // A message seen once has nothing to report.
        let (_, due) = b.note(Level::WARN, "Notifier", MSG, later + BURST_WINDOW);
        assert!(due.is_empty());
    }

    #[test]
    fn more_messages_than_tracked_report_the_oldest_early() {
        let mut b = Bursts::new();
        let t0 = Instant::now();
        b.note(Level::WARN, "x", "m0", t0);
        b.note(Level::WARN, "x", "m0", t0);
        let mut due = Vec::new();
        for k in 1..=MAX_BURSTS {
            due.extend(b.note(Level::WARN, "x", &format!("m{k}"), t0).1);
        }
        assert_eq!(due.len(), 1);
        assert_eq!((due[0].message.as_str(), due[0].repeats), ("m0", 1));
        assert_eq!(b.open.len(), MAX_BURSTS);
    }

    #[test]
    fn long_origins_are_cut_to_their_type_and_names_lose_their_quotes() {
        let long = format!("Notifier {{ listener_connections: {} }}", "x".repeat(4000));
        assert_eq!(origin_kind(&long), "Notifier");
        assert_eq!(origin_kind("\"Node::list()\""), "Node::list()");
        assert_eq!(origin_kind(""), "");
        let blob = "{".repeat(500);
        assert!(origin_kind(&blob).chars().count() <= MAX_ORIGIN_CHARS + 1);
    }

    #[test]
    fn the_default_filter_shows_the_workspace_at_info_and_parses() {
        let f = default_filter("wheel-sim");
        assert!(f.starts_with("warn,rig=info,"), "{f}");
        assert_eq!(f.matches("wheel_sim=info").count(), 1, "{f}");
        assert!(default_filter("soak-helper").contains(",soak_helper=info"));
        assert!(check_filter(&f).is_ok());
        assert!(check_filter("rig=debug,iceoryx2=warn").is_ok());
        assert!(check_filter("rig=loud").is_err());
    }

    /// Captures what a subscriber writes.
    #[derive(Clone, Default)]
    struct Capture(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Capture {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn iceoryx2_warnings_reach_the_subscriber_as_one_line_and_a_count() {
        let cap = Capture::default();
        let out = cap.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_env_filter(EnvFilter::new(default_filter("plant")))
            .with_writer(move || out.clone())
            .with_ansi(false)
            .event_format(Line)
            .finish();
        let fwd = Forwarder {
            bursts: Mutex::new(Bursts::new()),
        };
        let notifier = format!("Notifier {{ connections: {} }}", "y".repeat(1000));
        tracing::subscriber::with_default(subscriber, || {
            for _ in 0..313 {
                fwd.log(
                    LogLevel::Warn,
                    format_args!("{notifier}"),
                    format_args!("{MSG}"),
                );
            }
            // Below the filter: not shown, not counted.
            fwd.log(
                LogLevel::Info,
                format_args!("Node"),
                format_args!("created"),
            );
            tracing::info!(target: "rig::procs", "rig: shown at the default level");
            for s in fwd.bursts.lock().unwrap().take_all() {
                assert_eq!(s.repeats, 312);
                s.emit();
            }
        });
        let text = String::from_utf8(cap.0.lock().unwrap().clone()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert!(
            lines[0].starts_with("WARN ") && lines[0].contains(MSG),
            "{text}"
        );
        assert!(lines[0].ends_with("origin=Notifier"), "{text}");
        assert_eq!(lines[1], "INFO rig: shown at the default level");
        assert!(lines[2].contains(": iceoryx2: 312 × \""), "{text}");
        assert!(lines[2].contains("(suppressed) origin=Notifier"), "{text}");
        assert!(text.len() < 600, "{} bytes: {text}", text.len());
        // The exit path writes the same line as the subscriber.
        let s = Suppressed {
            level: Level::WARN,
            origin: "Notifier".into(),
            message: MSG.into(),
            repeats: 312,
        };
        assert_eq!(s.plain_line(), lines[2]);
    }
}
