//! A serial line opened as a real tty: `open(O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC)`,
//! termios raw mode (`cfmakeraw`: 8 data bits, no parity, no echo, no line editing, no
//! CR/LF translation), one stop bit, no flow control, `CLOCAL | CREAD`, the baud rate set with
//! `cfsetispeed`/`cfsetospeed`, `VMIN = VTIME = 0`; reads and writes wait with `ppoll`
//! (nanosecond timeouts). Anything that is a tty works unchanged: a USB–RS-485 adapter
//! (`/dev/ttyUSB0`, or its stable `/dev/serial/by-id/…` link), an on-board UART, or the
//! slave side of a pseudo-terminal ([`crate::pty`]).
//!
//! RS-485 direction switching is the adapter's business (USB adapters switch in hardware).
//! An adapter that echoes the master's own bytes is harmless to the protocol (requests are
//! ignored by the master, [`crate::protocol`]).
//!
//! # Device loss
//! When the device goes away — USB adapter unplugged, pty master closed — the kernel hangs
//! the tty up: `ppoll` reports `POLLHUP`/`POLLERR`, `read` returns 0 or fails with `EIO`,
//! `write` fails with `EIO`. All of these come out as [`SerialError::Disconnected`]; the port
//! is then dead and must be reopened ([`crate::driver`] does that).

use std::ffi::{CStr, CString};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};

/// Errors of the serial port.
#[derive(Debug, thiserror::Error)]
pub enum SerialError {
    /// The device could not be opened.
    #[error("serial {path}: open: {source}")]
    Open {
        /// Device path.
        path: PathBuf,
        /// OS error.
        source: io::Error,
    },
    /// The device is not a tty or refused a termios setting.
    #[error("serial {path}: {what}: {source}")]
    Config {
        /// Device path.
        path: PathBuf,
        /// The call that failed.
        what: &'static str,
        /// OS error.
        source: io::Error,
    },
    /// The baud rate has no termios constant.
    #[error("serial: unsupported baud rate {baud} (supported: {SUPPORTED_BAUDS:?})")]
    UnsupportedBaud {
        /// Requested rate.
        baud: u32,
    },
    /// The device hung up (unplugged, pty master closed). Reopen it.
    #[error("serial: device disconnected ({what})")]
    Disconnected {
        /// What showed it (`POLLHUP`, `read EOF`, `read: EIO`, …).
        what: &'static str,
    },
    /// Another I/O error.
    #[error("serial: {what}: {source}")]
    Io {
        /// The call that failed.
        what: &'static str,
        /// OS error.
        source: io::Error,
    },
}

/// Baud rates accepted by [`SerialPort::open`].
pub const SUPPORTED_BAUDS: [u32; 20] = [
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
    1000000, 1152000, 1500000, 2000000, 2500000, 3000000, 4000000,
];

fn speed_of(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        1200 => libc::B1200,
        2400 => libc::B2400,
        4800 => libc::B4800,
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        230400 => libc::B230400,
        460800 => libc::B460800,
        500000 => libc::B500000,
        576000 => libc::B576000,
        921600 => libc::B921600,
        1000000 => libc::B1000000,
        1152000 => libc::B1152000,
        1500000 => libc::B1500000,
        2000000 => libc::B2000000,
        2500000 => libc::B2500000,
        3000000 => libc::B3000000,
        4000000 => libc::B4000000,
        _ => return None,
    })
}

/// Puts the tty `fd` in raw mode at `baud` (module doc). Shared with the pty side.
pub(crate) fn configure_raw(
    fd: RawFd,
    speed: libc::speed_t,
) -> Result<(), (&'static str, io::Error)> {
    // SAFETY: termios is plain data; tcgetattr fills it completely on success.
    let mut t: libc::termios = unsafe { std::mem::zeroed() };
    // SAFETY: `fd` is an open descriptor owned by the caller; `t` is a valid termios.
    if unsafe { libc::tcgetattr(fd, &mut t) } != 0 {
        return Err(("tcgetattr (not a tty?)", io::Error::last_os_error()));
    }
    // SAFETY: `t` is a valid termios obtained above.
    unsafe { libc::cfmakeraw(&mut t) };
    t.c_cflag |= libc::CLOCAL | libc::CREAD;
    t.c_cflag &= !(libc::CSTOPB | libc::CRTSCTS);
    t.c_iflag &= !(libc::IXON | libc::IXOFF | libc::IXANY);
    t.c_cc[libc::VMIN] = 0;
    t.c_cc[libc::VTIME] = 0;
    // SAFETY: `t` is a valid termios; the speed is a termios constant.
    if unsafe { libc::cfsetispeed(&mut t, speed) } != 0 {
        return Err(("cfsetispeed", io::Error::last_os_error()));
    }
    // SAFETY: as above.
    if unsafe { libc::cfsetospeed(&mut t, speed) } != 0 {
        return Err(("cfsetospeed", io::Error::last_os_error()));
    }
    // SAFETY: `fd` is open, `t` valid.
    if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &t) } != 0 {
        return Err(("tcsetattr", io::Error::last_os_error()));
    }
    // tcsetattr succeeds if any change was applied: read back and check the raw bits took.
    // SAFETY: as for the first tcgetattr.
    let mut back: libc::termios = unsafe { std::mem::zeroed() };
    // SAFETY: `fd` is open, `back` valid.
    if unsafe { libc::tcgetattr(fd, &mut back) } != 0 {
        return Err(("tcgetattr", io::Error::last_os_error()));
    }
    if back.c_lflag & (libc::ICANON | libc::ECHO) != 0 || back.c_cflag & libc::CSIZE != libc::CS8 {
        return Err((
            "tcsetattr (raw mode not applied)",
            io::Error::from(io::ErrorKind::Unsupported),
        ));
    }
    // Drop whatever was queued before we took the line.
    // SAFETY: `fd` is open.
    unsafe { libc::tcflush(fd, libc::TCIOFLUSH) };
    Ok(())
}

/// Opens `path` and configures it; no allocation (the driver reconnects with it per tick).
pub(crate) fn open_raw(
    path: &CStr,
    speed: libc::speed_t,
) -> Result<OwnedFd, (&'static str, io::Error)> {
    // SAFETY: `path` is a valid NUL-terminated string.
    let fd = unsafe {
        libc::open(
            path.as_ptr(),
            libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC,
        )
    };
    if fd < 0 {
        return Err(("open", io::Error::last_os_error()));
    }
    // SAFETY: `fd` was just returned by open and is owned by nobody else.
    let owned = unsafe { OwnedFd::from_raw_fd(fd) };
    configure_raw(owned.as_raw_fd(), speed)?;
    Ok(owned)
}

/// Waits until `fd` is ready for `events` or `timeout_ns` passes. Returns the revents
/// (0 on timeout). `EINTR` counts as a timeout of what is left (the caller loops on a
/// deadline).
pub(crate) fn wait_fd(
    fd: RawFd,
    events: libc::c_short,
    timeout_ns: u64,
) -> io::Result<libc::c_short> {
    let mut p = libc::pollfd {
        fd,
        events,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000).min(i64::MAX as u64) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask.
    let rc = unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
    if rc < 0 {
        let e = io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EINTR) {
            return Ok(0);
        }
        return Err(e);
    }
    Ok(if rc == 0 { 0 } else { p.revents })
}

/// An open serial line in raw mode.
#[derive(Debug)]
pub struct SerialPort {
    fd: OwnedFd,
}

impl SerialPort {
    /// Opens `path` (a tty) at `baud` in raw mode (module doc).
    pub fn open(path: &Path, baud: u32) -> Result<Self, SerialError> {
        let speed = speed_of(baud).ok_or(SerialError::UnsupportedBaud { baud })?;
        let c = path_cstring(path)?;
        Self::open_cstr(&c, speed).map_err(|(what, source)| {
            if what == "open" {
                SerialError::Open {
                    path: path.to_path_buf(),
                    source,
                }
            } else {
                SerialError::Config {
                    path: path.to_path_buf(),
                    what,
                    source,
                }
            }
        })
    }

    /// As [`Self::open`] with a prepared path and termios speed; allocation-free.
    pub(crate) fn open_cstr(
        path: &CStr,
        speed: libc::speed_t,
    ) -> Result<Self, (&'static str, io::Error)> {
        open_raw(path, speed).map(|fd| Self { fd })
    }

    /// Writes all of `bytes`, waiting at most `timeout_ns` (ns) each time the line does not
    /// take more. Allocation-free.
    pub fn write_all(&mut self, mut bytes: &[u8], timeout_ns: u64) -> Result<(), SerialError> {
        while !bytes.is_empty() {
            // SAFETY: the fd is open; `bytes` is a valid buffer of the given length.
            let n = unsafe { libc::write(self.fd.as_raw_fd(), bytes.as_ptr().cast(), bytes.len()) };
            if n > 0 {
                bytes = &bytes[n as usize..];
                continue;
            }
            let e = io::Error::last_os_error();
            match e.raw_os_error() {
                Some(libc::EINTR) => {}
                Some(libc::EAGAIN) => {
                    let rev = wait_fd(self.fd.as_raw_fd(), libc::POLLOUT, timeout_ns).map_err(
                        |source| SerialError::Io {
                            what: "ppoll",
                            source,
                        },
                    )?;
                    check_hangup(rev)?;
                    if rev == 0 {
                        return Err(SerialError::Io {
                            what: "write timeout",
                            source: io::Error::from(io::ErrorKind::TimedOut),
                        });
                    }
                }
                Some(libc::EIO) | Some(libc::ENXIO) | Some(libc::ENODEV) | Some(libc::EPIPE) => {
                    return Err(SerialError::Disconnected { what: "write: EIO" })
                }
                _ => {
                    return Err(SerialError::Io {
                        what: "write",
                        source: e,
                    })
                }
            }
        }
        Ok(())
    }

    /// Reads what is available into `buf`, waiting at most `timeout_ns` (ns) for the first
    /// byte. Returns 0 on timeout. Allocation-free.
    pub fn read_timeout(&mut self, buf: &mut [u8], timeout_ns: u64) -> Result<usize, SerialError> {
        let rev = wait_fd(self.fd.as_raw_fd(), libc::POLLIN, timeout_ns).map_err(|source| {
            SerialError::Io {
                what: "ppoll",
                source,
            }
        })?;
        if rev == 0 {
            return Ok(0);
        }
        if rev & libc::POLLIN == 0 {
            check_hangup(rev)?;
            return Ok(0);
        }
        // SAFETY: the fd is open; `buf` is a valid writable buffer of the given length.
        let n = unsafe { libc::read(self.fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n > 0 {
            return Ok(n as usize);
        }
        if n == 0 {
            // Non-blocking raw tty: "no data" is EAGAIN, so 0 is end of file (hang-up).
            return Err(SerialError::Disconnected { what: "read EOF" });
        }
        let e = io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EAGAIN) | Some(libc::EINTR) => Ok(0),
            Some(libc::EIO) | Some(libc::ENXIO) | Some(libc::ENODEV) => {
                Err(SerialError::Disconnected { what: "read: EIO" })
            }
            _ => Err(SerialError::Io {
                what: "read",
                source: e,
            }),
        }
    }

    /// Discards bytes received but not read (`tcflush(TCIFLUSH)`).
    pub fn flush_input(&mut self) -> Result<(), SerialError> {
        // SAFETY: the fd is open.
        if unsafe { libc::tcflush(self.fd.as_raw_fd(), libc::TCIFLUSH) } != 0 {
            return Err(SerialError::Io {
                what: "tcflush",
                source: io::Error::last_os_error(),
            });
        }
        Ok(())
    }
}

impl AsRawFd for SerialPort {
    fn as_raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

fn check_hangup(revents: libc::c_short) -> Result<(), SerialError> {
    if revents & libc::POLLHUP != 0 {
        Err(SerialError::Disconnected { what: "POLLHUP" })
    } else if revents & libc::POLLERR != 0 {
        Err(SerialError::Disconnected { what: "POLLERR" })
    } else if revents & libc::POLLNVAL != 0 {
        Err(SerialError::Disconnected { what: "POLLNVAL" })
    } else {
        Ok(())
    }
}

/// The termios speed constant of `baud`.
pub(crate) fn termios_speed(baud: u32) -> Result<libc::speed_t, SerialError> {
    speed_of(baud).ok_or(SerialError::UnsupportedBaud { baud })
}

/// `path` as a C string (refuses interior NULs).
pub(crate) fn path_cstring(path: &Path) -> Result<CString, SerialError> {
    use std::os::unix::ffi::OsStrExt;
    CString::new(path.as_os_str().as_bytes()).map_err(|_| SerialError::Open {
        path: path.to_path_buf(),
        source: io::Error::from(io::ErrorKind::InvalidInput),
    })
}
