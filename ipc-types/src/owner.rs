//! Owner-only resources on a shared host (issue 12, item 9).
//!
//! iceoryx2 0.10 keeps a rig's shared memory in `/dev/shm/<prefix>…` (created 0600, except the
//! per-prefix node-management file `<prefix>node.<version>.global_mgmt`, which it makes 0666
//! with no setting to change that) and its node and service metadata under the configuration's
//! root path (default `/tmp/iceoryx2/`, made 0750 by the first user, which locks every other
//! user out: `listing nodes: InsufficientPermissions`). The rig therefore:
//!
//! - gives iceoryx2 a root of its own per user, [`root_dir`] (`/tmp/hil-rig-<uid>/`, 0700),
//!   created and checked by [`ensure_root_dir`]: a folder that is not ours, is a symbolic
//!   link or is open to others is refused, naming it and its owner;
//! - chooses an unpredictable default prefix, [`fresh_prefix`] (`rig<pid>-<64 random
//!   bits>_`), so nobody can plant a file for it in advance;
//! - refuses a prefix under which `/dev/shm` holds a file of another user
//!   ([`foreign_prefix_file`]: planted, or another user's rig), naming the file and its owner;
//! - makes every file of the prefix owner-only ([`restrict_prefix_files`], run after each
//!   node creation: the 0666 management file becomes 0600).

use std::fmt;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Where POSIX shared memory lives on Linux (iceoryx2's segments).
pub const SHM_DIR: &str = "/dev/shm";

/// The effective user id of this process.
pub fn euid() -> u32 {
    // SAFETY: geteuid cannot fail and has no preconditions.
    unsafe { libc::geteuid() }
}

/// `uid` with its user name when the user database knows it (`65534 (nobody)`).
pub fn owner_name(uid: u32) -> String {
    let mut pw: libc::passwd = zeroed_passwd();
    let mut buf = vec![0 as libc::c_char; 4096];
    let mut out: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: valid pointers to a passwd, a buffer of the given length and an out pointer.
    let rc = unsafe { libc::getpwuid_r(uid, &mut pw, buf.as_mut_ptr(), buf.len(), &mut out) };
    if rc == 0 && !out.is_null() && !pw.pw_name.is_null() {
        // SAFETY: getpwuid_r succeeded: pw_name points to a NUL-terminated string in `buf`.
        let name = unsafe { std::ffi::CStr::from_ptr(pw.pw_name) };
        format!("{uid} ({})", name.to_string_lossy())
    } else {
        uid.to_string()
    }
}

fn zeroed_passwd() -> libc::passwd {
    // SAFETY: passwd is plain data (integers and pointers); all-zero is a valid value.
    unsafe { std::mem::zeroed() }
}

/// iceoryx2's root folder for this user's rigs: `/tmp/hil-rig-<euid>/`.
pub fn root_dir() -> PathBuf {
    PathBuf::from(format!("/tmp/hil-rig-{}/", euid()))
}

/// A resource of the rig that belongs to somebody else, or is open to others.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Foreign {
    /// The file or folder.
    pub path: PathBuf,
    /// Its owner's uid.
    pub uid: u32,
    /// Its permission bits.
    pub mode: u32,
    /// What is wrong with it.
    pub why: &'static str,
}

impl fmt::Display for Foreign {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} (owner uid {}, mode {:04o}) {}",
            self.path.display(),
            owner_name(self.uid),
            self.mode & 0o7777,
            self.why
        )
    }
}

/// Creates [`root_dir`] with mode 0700 when it does not exist and checks it: a real folder
/// (not a symbolic link), owned by this user, with no access for group or others. Returns
/// the folder, or what is wrong with it.
pub fn ensure_root_dir() -> Result<PathBuf, Foreign> {
    let dir = root_dir();
    let made = std::fs::DirBuilder::new().mode(0o700).create(&dir).is_ok();
    let foreign = |uid: u32, mode: u32, why: &'static str| Foreign {
        path: dir.clone(),
        uid,
        mode,
        why,
    };
    let md = std::fs::symlink_metadata(&dir)
        .map_err(|_| foreign(euid(), 0, "cannot be created or read"))?;
    if !md.file_type().is_dir() {
        return Err(foreign(
            md.uid(),
            md.mode(),
            "is not a folder (planted?): remove it",
        ));
    }
    if md.uid() != euid() {
        return Err(foreign(
            md.uid(),
            md.mode(),
            "belongs to another user (planted?): remove it, or run as its owner",
        ));
    }
    if made {
        // Exactly 0700, whatever the umask took away.
        let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
    } else if md.mode() & 0o077 != 0 {
        return Err(foreign(
            md.uid(),
            md.mode(),
            "is open to group or others: make it 0700 (chmod 700) or remove it",
        ));
    }
    Ok(dir)
}

/// The files of `/dev/shm` whose name starts with `prefix`, with their metadata.
fn prefix_files(prefix: &str) -> Vec<(PathBuf, std::fs::Metadata)> {
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let mut out: Vec<(PathBuf, std::fs::Metadata)> = entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .filter_map(|e| Some((e.path(), std::fs::symlink_metadata(e.path()).ok()?)))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// The first file of `/dev/shm` under `prefix` that belongs to another user (planted in
/// advance, or another user's rig on the same prefix).
pub fn foreign_prefix_file(prefix: &str) -> Option<Foreign> {
    let me = euid();
    prefix_files(prefix)
        .into_iter()
        .find(|(_, md)| md.uid() != me)
        .map(|(path, md)| Foreign {
            path,
            uid: md.uid(),
            mode: md.mode(),
            why: "belongs to another user (planted, or another user's rig)",
        })
}

/// Makes every file of this user under `prefix` in `/dev/shm` owner-only (0600) where it
/// gives group or others any access (iceoryx2's 0666 node-management file). Returns the
/// files changed with their former mode.
pub fn restrict_prefix_files(prefix: &str) -> Vec<(PathBuf, u32)> {
    let me = euid();
    let mut changed = Vec::new();
    for (path, md) in prefix_files(prefix) {
        if md.uid() == me && md.file_type().is_file() && md.mode() & 0o077 != 0 {
            let to = md.mode() & 0o700 & !0o111;
            if std::fs::set_permissions(&path, std::fs::Permissions::from_mode(to)).is_ok() {
                changed.push((path, md.mode() & 0o7777));
            }
        }
    }
    changed
}

/// A default prefix nobody can guess: `<head><pid>-<16 hex digits>_`, the digits from
/// `/dev/urandom`. The pid lets a later run find the prefix of a crashed one
/// ([`default_prefix_pid`]).
pub fn fresh_prefix(head: &str) -> String {
    use std::io::Read;
    let mut bytes = [0u8; 8];
    let random = std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map(|()| u64::from_ne_bytes(bytes))
        .unwrap_or_else(|_| {
            use std::hash::{BuildHasher, Hasher};
            // RandomState is seeded from the OS: a fallback as unpredictable.
            let mut h = std::collections::hash_map::RandomState::new().build_hasher();
            h.write_u32(std::process::id());
            h.finish()
        });
    format!("{head}{}-{random:016x}_", std::process::id())
}

/// The pid and the prefix of a default prefix `<head><pid>_` or `<head><pid>-<hex>_` that
/// `name` (a `/dev/shm` file name) starts with.
pub fn default_prefix_pid<'a>(name: &'a str, head: &str) -> Option<(u32, &'a str)> {
    let rest = name.strip_prefix(head)?;
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    if digits == 0 {
        return None;
    }
    let pid: u32 = rest[..digits].parse().ok()?;
    let after = &rest[digits..];
    let len = if after.starts_with('_') {
        0
    } else {
        let tail = after.strip_prefix('-')?;
        let hex = tail.bytes().take_while(u8::is_ascii_hexdigit).count();
        if hex == 0 || !tail[hex..].starts_with('_') {
            return None;
        }
        1 + hex
    };
    Some((pid, &name[..head.len() + digits + len + 1]))
}

/// True when the file at `path` belongs to this user.
pub fn is_ours(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|md| md.uid() == euid())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_prefixes_are_found_in_file_names_old_and_new() {
        assert_eq!(
            default_prefix_pid("rig42_node.0_10_0.global_mgmt", "rig"),
            Some((42, "rig42_"))
        );
        assert_eq!(
            default_prefix_pid("rig42-00ff1a_xyz", "rig"),
            Some((42, "rig42-00ff1a_"))
        );
        assert_eq!(default_prefix_pid("rig42-zz_xyz", "rig"), None);
        assert_eq!(default_prefix_pid("rigA_x", "rig"), None);
        assert_eq!(default_prefix_pid("ring7_x", "rig"), None);
        assert_eq!(default_prefix_pid("ring7_x", "ring"), Some((7, "ring7_")));
        let p = fresh_prefix("rig");
        assert_eq!(
            default_prefix_pid(&format!("{p}node"), "rig"),
            Some((std::process::id(), p.as_str()))
        );
        assert_ne!(p, fresh_prefix("rig"), "two fresh prefixes are equal");
    }
}
