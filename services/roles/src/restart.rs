//! Scripted restarts (`role_restart`): one mechanism for every role that has one
//! (guidance, attitude; see docs/architecture.md, "Restarting a role").
//!
//! At the sampling tick of the restart the role saves its state before the tick and the
//! part of the tick's input it reads ([`Restarter::restart_now`]) to
//! `RUN_DIR/restart-<role>.bin` (bincode: a [`RestartHead`] followed by the role's own
//! part, written to a temporary file and renamed), and kills itself (SIGKILL). The rig
//! reads only the head ([`read_head`]): it restarts the process only when the head's
//! generation is one more than the restarts it has done, so any other death is still a
//! fault. The new process finds the file ([`Restarter::from_run_dir`]), restores its state
//! from it and first finishes the interrupted tick (`node::Role::resume`).

use std::path::{Path, PathBuf};

use bincode::Options as _;
use node::NodeError;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::events::Timeline;

/// What every restart point starts with: what the rig reads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RestartHead {
    /// Restarts of this role in the run, this one included (1 for the first).
    pub generation: u32,
    /// The `role_restart` events of this role carried out, this one included (bit set).
    pub done: u64,
    /// \[tick\] the tick the process was killed at (it finishes it after the restart).
    pub tick: u64,
    /// \[s\] its time.
    pub t_s: f64,
}

/// A restart point: the head and the role's part `S` (its state before the tick and the
/// part of the tick's input it reads).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RestartPoint<S> {
    /// What the rig reads.
    pub head: RestartHead,
    /// The role's part.
    pub state: S,
}

/// File of `role`'s restart point in the run folder: `restart-<role>.bin`.
pub fn file_name(role: ipc_types::Role) -> String {
    format!("restart-{}.bin", role.slug())
}

/// The bytes of `dir/`[`file_name`]: `None` when there is none.
fn read_bytes(dir: &Path, role: ipc_types::Role) -> Result<Option<Vec<u8>>, String> {
    let path = dir.join(file_name(role));
    match std::fs::read(&path) {
        Ok(b) => Ok(Some(b)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(format!("{}: {e}", path.display())),
    }
}

/// The head of `role`'s restart point in `dir` (what the rig reads): `None` when there is
/// none; a damaged one is an error naming the file.
pub fn read_head(dir: &Path, role: ipc_types::Role) -> Result<Option<RestartHead>, String> {
    let Some(b) = read_bytes(dir, role)? else {
        return Ok(None);
    };
    // The head is the file's first field; the role's part follows.
    bincode::DefaultOptions::new()
        .with_fixint_encoding()
        .allow_trailing_bytes()
        .deserialize(&b)
        .map(Some)
        .map_err(|e| bad_file(dir, role, &e))
}

fn bad_file(dir: &Path, role: ipc_types::Role, e: &bincode::Error) -> String {
    format!(
        "{}: not a restart point of {} ({e})",
        dir.join(file_name(role)).display(),
        role.slug()
    )
}

impl<S: Serialize + DeserializeOwned> RestartPoint<S> {
    /// Writes `dir/`[`file_name`] (a temporary file renamed over it: never half written).
    pub fn write(&self, dir: &Path, role: ipc_types::Role) -> Result<(), NodeError> {
        let bytes = bincode::serialize(self).map_err(crate::model_err)?;
        let tmp = dir.join(format!("{}.tmp", file_name(role)));
        std::fs::write(&tmp, bytes)
            .and_then(|()| std::fs::rename(&tmp, dir.join(file_name(role))))
            .map_err(|source| NodeError::Io { path: tmp, source })
    }

    /// Reads `role`'s restart point in `dir`: `None` when there is none; a damaged one is
    /// an error naming the file.
    pub fn read(dir: &Path, role: ipc_types::Role) -> Result<Option<Self>, String> {
        let Some(b) = read_bytes(dir, role)? else {
            return Ok(None);
        };
        bincode::deserialize(&b)
            .map(Some)
            .map_err(|e| bad_file(dir, role, &e))
    }
}

/// A role's side of its scripted restarts: which are done, where the point goes, and the
/// point this process resumes from.
#[derive(Debug)]
pub struct Restarter<S> {
    role: ipc_types::Role,
    /// The run folder (processes only).
    run_dir: Option<PathBuf>,
    /// Restarts so far (0 in the first process) and the `role_restart` events done.
    generation: u32,
    done: u64,
    resume: Option<RestartPoint<S>>,
}

impl<S: Serialize + DeserializeOwned> Restarter<S> {
    /// In process: no run folder (a restart is refused at load there).
    pub fn in_process(role: ipc_types::Role) -> Self {
        Self {
            role,
            run_dir: None,
            generation: 0,
            done: 0,
            resume: None,
        }
    }

    /// The process of `role` in run folder `dir`: a restart point there means this process
    /// is a restarted one (it resumes from it).
    pub fn from_run_dir(role: ipc_types::Role, dir: &Path) -> Result<Self, NodeError> {
        let resume = RestartPoint::<S>::read(dir, role).map_err(|m| NodeError::Config {
            path: dir.join(file_name(role)),
            message: m,
        })?;
        let mut r = Self::in_process(role);
        r.run_dir = Some(dir.to_path_buf());
        if let Some(p) = resume {
            tracing::info!(
                "{}: restart {} from the state saved at tick {} (t = {} s)",
                role.slug(),
                p.head.generation,
                p.head.tick,
                p.head.t_s
            );
            (r.generation, r.done) = (p.head.generation, p.head.done);
            r.resume = Some(p);
        }
        Ok(r)
    }

    /// A restarter that resumes from `point`, as [`Self::from_run_dir`] finds one (tests).
    #[cfg(test)]
    pub(crate) fn resuming_from(role: ipc_types::Role, point: RestartPoint<S>) -> Self {
        let mut r = Self::in_process(role);
        (r.generation, r.done) = (point.head.generation, point.head.done);
        r.resume = Some(point);
        r
    }

    /// The saved state this process resumes from, until [`Self::take_resume`] takes it.
    pub fn resuming(&self) -> Option<&RestartPoint<S>> {
        self.resume.as_ref()
    }

    /// Takes the point this process resumes from (once).
    pub fn take_resume(&mut self) -> Option<RestartPoint<S>> {
        self.resume.take()
    }

    /// The restarts of this role active in the bit set `events` and not done yet (0:
    /// none). Allocation-free.
    pub fn pending(&self, timeline: &Timeline, events: u64) -> u64 {
        if events == 0 {
            return 0;
        }
        events & timeline.restart_events(self.role) & !self.done
    }

    /// Saves the restart point of tick `tick` at `t_s` (events `restart` carried out, the
    /// role's part `state`) and kills this process.
    pub fn restart_now(
        &mut self,
        restart: u64,
        tick: u64,
        t_s: f64,
        state: S,
    ) -> Result<(), NodeError> {
        let slug = self.role.slug();
        let dir = self.run_dir.as_deref().ok_or_else(|| {
            NodeError::Model(format!(
                "{slug}: role_restart needs the processes (no run folder in process)"
            ))
        })?;
        RestartPoint {
            head: RestartHead {
                generation: self.generation + 1,
                done: self.done | restart,
                tick,
                t_s,
            },
            state,
        }
        .write(dir, self.role)?;
        tracing::warn!(
            "{slug}: killed by a scripted role_restart at tick {tick} (t = {t_s} s); state saved in {}",
            dir.join(file_name(self.role)).display()
        );
        crate::events::kill_self();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rig_reads_the_head_of_any_roles_point() {
        // Truth: the layout (head first) and bincode's field order.
        let dir = std::env::temp_dir().join(format!("restart-head-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = RestartPoint {
            head: RestartHead {
                generation: 2,
                done: 0b101,
                tick: 7200,
                t_s: 7200.0,
            },
            state: ([1.5f64, -2.0], Some(9u64), String::from("x")),
        };
        let role = ipc_types::Role::Attitude;
        assert_eq!(read_head(&dir, role).unwrap(), None);
        p.write(&dir, role).unwrap();
        assert_eq!(read_head(&dir, role).unwrap(), Some(p.head));
        assert_eq!(RestartPoint::read(&dir, role).unwrap(), Some(p));
        std::fs::write(dir.join(file_name(role)), b"xy").unwrap();
        let e = read_head(&dir, role).unwrap_err();
        assert!(
            e.contains("restart-attitude.bin: not a restart point of attitude"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
