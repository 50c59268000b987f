//! The master side of a pseudo-terminal, for a simulated device that a driver reaches through
//! the slave path exactly as it would reach a USB–serial adapter (`posix_openpt`, `grantpt`,
//! `unlockpt`, `ptsname_r`).
//!
//! The simulator also keeps a descriptor of the slave open (never read): without it the
//! master sees a hang-up (`POLLHUP`, `read` → `EIO`) whenever no driver has the slave open,
//! e.g. between a driver's disconnect and its reconnect. The slave is put in raw mode at
//! once (no echo, no CR/LF translation), before any driver opens it.
//!
//! A stable path: with `link`, a symbolic link is created to the slave (atomically, by
//! `rename` of a temporary link), like the `/dev/serial/by-id/…` links udev makes for USB
//! adapters. A re-created pty (a simulated unplug and replug) usually gets another
//! `/dev/pts/N`; the link follows it, so a driver configured with the link reconnects.

use std::ffi::CStr;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use crate::serial::{configure_raw, wait_fd};

/// Errors of the pseudo-terminal.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    /// A call of the pty setup failed.
    #[error("pty: {what}: {source}")]
    Setup {
        /// The call.
        what: &'static str,
        /// OS error.
        source: io::Error,
    },
    /// The stable link could not be made.
    #[error("pty: link {path}: {source}")]
    Link {
        /// Link path.
        path: PathBuf,
        /// OS error.
        source: io::Error,
    },
}

fn setup_err(what: &'static str) -> PtyError {
    PtyError::Setup {
        what,
        source: io::Error::last_os_error(),
    }
}

/// An open pseudo-terminal: master (non-blocking) plus a keep-alive slave descriptor.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    _slave_keepalive: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

impl Pty {
    /// Opens a new pty, raw mode on the slave; with `link`, points that path at the slave.
    pub fn open(link: Option<&Path>) -> Result<Self, PtyError> {
        // SAFETY: plain call; the result is checked.
        let m = unsafe { libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC) };
        if m < 0 {
            return Err(setup_err("posix_openpt"));
        }
        // SAFETY: `m` is a new descriptor owned by nobody else.
        let master = unsafe { OwnedFd::from_raw_fd(m) };
        // SAFETY: `master` is an open pty master.
        if unsafe { libc::grantpt(master.as_raw_fd()) } != 0 {
            return Err(setup_err("grantpt"));
        }
        // SAFETY: as above.
        if unsafe { libc::unlockpt(master.as_raw_fd()) } != 0 {
            return Err(setup_err("unlockpt"));
        }
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: `name` is a writable buffer of the given length.
        if unsafe { libc::ptsname_r(master.as_raw_fd(), name.as_mut_ptr(), name.len()) } != 0 {
            return Err(setup_err("ptsname_r"));
        }
        // SAFETY: ptsname_r wrote a NUL-terminated string into `name`.
        let cname = unsafe { CStr::from_ptr(name.as_ptr()) };
        let slave_path = PathBuf::from(std::ffi::OsStr::from_bytes(cname.to_bytes()));
        // SAFETY: `cname` is a valid C string.
        let s = unsafe {
            libc::open(
                cname.as_ptr(),
                libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
            )
        };
        if s < 0 {
            return Err(setup_err("open slave"));
        }
        // SAFETY: `s` is a new descriptor owned by nobody else.
        let slave = unsafe { OwnedFd::from_raw_fd(s) };
        configure_raw(slave.as_raw_fd(), libc::B115200)
            .map_err(|(what, source)| PtyError::Setup { what, source })?;
        // SAFETY: `master` is open; F_GETFL/F_SETFL take and return flags.
        let fl = unsafe { libc::fcntl(master.as_raw_fd(), libc::F_GETFL) };
        // SAFETY: as above.
        if fl < 0
            || unsafe { libc::fcntl(master.as_raw_fd(), libc::F_SETFL, fl | libc::O_NONBLOCK) } < 0
        {
            return Err(setup_err("fcntl O_NONBLOCK"));
        }
        let link = match link {
            Some(l) => {
                let tmp = l.with_extension("tmp-link");
                let _ = std::fs::remove_file(&tmp);
                std::os::unix::fs::symlink(&slave_path, &tmp)
                    .and_then(|_| std::fs::rename(&tmp, l))
                    .map_err(|source| PtyError::Link {
                        path: l.to_path_buf(),
                        source,
                    })?;
                Some(l.to_path_buf())
            }
            None => None,
        };
        Ok(Self {
            master,
            _slave_keepalive: slave,
            slave_path,
            link,
        })
    }

    /// The slave device (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The stable link, if one was asked for.
    pub fn link(&self) -> Option<&Path> {
        self.link.as_deref()
    }

    /// Waits up to `timeout_ns` (ns) for bytes from the driver; returns how many were read
    /// into `buf` (0 on timeout).
    pub fn read_timeout(&mut self, buf: &mut [u8], timeout_ns: u64) -> io::Result<usize> {
        let rev = wait_fd(self.master.as_raw_fd(), libc::POLLIN, timeout_ns)?;
        if rev & libc::POLLIN == 0 {
            return Ok(0);
        }
        // SAFETY: the fd is open; `buf` is a valid writable buffer of the given length.
        let n = unsafe { libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n >= 0 {
            return Ok(n as usize);
        }
        let e = io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EAGAIN) | Some(libc::EINTR) | Some(libc::EIO) => Ok(0),
            _ => Err(e),
        }
    }

    /// Writes `bytes` towards the driver. Returns false (nothing or part written) when the
    /// slave's input queue is full, i.e. nobody reads: a reply lost on the line.
    pub fn write(&mut self, mut bytes: &[u8]) -> io::Result<bool> {
        while !bytes.is_empty() {
            // SAFETY: the fd is open; `bytes` is a valid buffer of the given length.
            let n =
                unsafe { libc::write(self.master.as_raw_fd(), bytes.as_ptr().cast(), bytes.len()) };
            if n > 0 {
                bytes = &bytes[n as usize..];
                continue;
            }
            let e = io::Error::last_os_error();
            match e.raw_os_error() {
                Some(libc::EINTR) => {}
                Some(libc::EAGAIN) | Some(libc::EIO) => return Ok(false),
                _ => return Err(e),
            }
        }
        Ok(true)
    }
}

impl AsRawFd for Pty {
    fn as_raw_fd(&self) -> RawFd {
        self.master.as_raw_fd()
    }
}

impl Drop for Pty {
    /// Removes the link first (a driver that reopens it then finds nothing), then closes the
    /// slave and the master: the driver's open slave is hung up.
    fn drop(&mut self) {
        if let Some(l) = &self.link {
            // Only remove the link if it still points at our slave.
            if std::fs::read_link(l).is_ok_and(|t| t == self.slave_path) {
                let _ = std::fs::remove_file(l);
            }
        }
    }
}
