//! What a run records, and the one place its row formats are written.
//!
//! | file | header | row |
//! |---|---|---|
//! | `records.csv` | [`RECORDS_HEADER`] | [`record_row`]: one decimated tick ([`TickRecord`]) |
//! | `guidance.csv` | [`GUIDANCE_HEADER`] | [`guidance_row`]: one guidance update ([`UpdateInfo`]) |
//! | `events.csv` | [`crate::events::EVENTS_HEADER`] | [`crate::events::event_row`]: a scripted event started or ended |
//!
//! In a process, the plant and guidance roles append each row to their file with one
//! `write` ([`RowFile`]), so a row once written survives any later fault. In process, the
//! driver hands the same records to a [`Sink`].

use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use guidance::online::UpdateInfo;
use node::NodeError;
use plant::Navigation;

/// Header line of `records.csv` (without the newline).
pub const RECORDS_HEADER: &str = "t_s,r_m,xi_rad,phi_rad,vr_m_s,vt_m_s,vn_m_s,mass_kg,alpha_c_rad,beta_c_rad,alpha_a_rad,beta_a_rad,pointing_err_rad,mx_nm,my_nm,mz_nm,wx_rad_s,wy_rad_s,wz_rad_s,n0p_m_s2,hx_nms,hy_nms,hz_nms,events,nav_err_m,nav_err_m_s";

/// Header line of `guidance.csv` (without the newline).
pub const GUIDANCE_HEADER: &str =
    "k,t_s,tau,tau_next,tf_s,t_final_pred_s,dtf_s,dr_m,dv_m_s,dmu,max_dalpha_rad,max_dbeta_rad,last";

/// One decimated per-tick record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickRecord {
    /// \[s\] time.
    pub t_s: f64,
    /// Navigation at the tick.
    pub nav: Navigation,
    /// \[rad\] commanded thrust angles.
    pub alpha_c: f64,
    /// \[rad\] commanded β.
    pub beta_c: f64,
    /// \[rad\] actual thrust angles (eqs. 47–48).
    pub alpha_a: f64,
    /// \[rad\] actual β.
    pub beta_a: f64,
    /// \[rad\] principal angle between R and R_c.
    pub pointing_err_rad: f64,
    /// \[N m\] applied body torque.
    pub torque_b_nm: [f64; 3],
    /// \[m/s²\] perturbed thrust acceleration parameter n0ᵖ (eq. 54).
    pub n0p_m_s2: f64,
    /// \[N m s\] wheel momenta, body axes (0 for the ideal wheels).
    pub wheel_momentum_nms: [f64; 3],
    /// [-] bit set of the scripted events active at the tick (`roles::events`).
    pub events: u64,
    /// \[m\] |published − truth| ECI position (0 without a navigation error).
    pub nav_err_m: f64,
    /// \[m/s\] |published − truth| ECI velocity.
    pub nav_err_m_s: f64,
}

/// Appends the `records.csv` row of `r` (with its newline) to `out`.
pub fn record_row(out: &mut String, r: &TickRecord) {
    let x = &r.nav.polar;
    let w = &r.nav.omega_b_rad_s;
    let _ = writeln!(
        out,
        "{},{},{},{:e},{:e},{},{:e},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{},{:e},{:e}",
        r.t_s,
        x[0],
        x[1],
        x[2],
        x[3],
        x[4],
        x[5],
        r.nav.mass_kg,
        r.alpha_c,
        r.beta_c,
        r.alpha_a,
        r.beta_a,
        r.pointing_err_rad,
        r.torque_b_nm[0],
        r.torque_b_nm[1],
        r.torque_b_nm[2],
        w[0],
        w[1],
        w[2],
        r.n0p_m_s2,
        r.wheel_momentum_nms[0],
        r.wheel_momentum_nms[1],
        r.wheel_momentum_nms[2],
        r.events,
        r.nav_err_m,
        r.nav_err_m_s
    );
}

/// Appends the `guidance.csv` row of `i` (with its newline) to `out`.
pub fn guidance_row(out: &mut String, i: &UpdateInfo) {
    let _ = writeln!(
        out,
        "{},{},{},{},{},{},{},{},{},{:e},{:e},{:e},{}",
        i.k,
        i.t_s,
        i.tau,
        i.tau_next,
        i.tf_s,
        i.t_final_pred_s,
        i.dtf_s,
        i.dr_m,
        i.dv_m_s,
        i.dmu,
        i.max_dalpha_rad,
        i.max_dbeta_rad,
        u8::from(i.last)
    );
}

/// Where an in-process run's records go (files, memory, nowhere). Called only on recorded
/// ticks, at guidance updates and at the checkpoint, never on every tick.
pub trait Sink {
    /// A recorded tick.
    fn tick(&mut self, r: &TickRecord) -> anyhow::Result<()>;
    /// A guidance update.
    fn interval(&mut self, info: &UpdateInfo) -> anyhow::Result<()>;
    /// A scripted event started or ended (default: dropped).
    fn event(
        &mut self,
        _tr: &crate::events::Transition,
        _e: &crate::events::Event,
    ) -> anyhow::Result<()> {
        Ok(())
    }
    /// The run's checkpoint at `checkpoint_at_tau` (default: dropped).
    fn checkpoint(&mut self, _c: &crate::LoopCheckpoint) -> anyhow::Result<()> {
        Ok(())
    }
}

/// A sink that drops everything.
pub struct NullSink;

impl Sink for NullSink {
    fn tick(&mut self, _r: &TickRecord) -> anyhow::Result<()> {
        Ok(())
    }
    fn interval(&mut self, _info: &UpdateInfo) -> anyhow::Result<()> {
        Ok(())
    }
}

/// A file of a run folder that a process appends rows to, each with one `write`
/// (`O_APPEND`); the row buffer is reused (no allocation once grown).
pub struct RowFile {
    file: File,
    path: PathBuf,
    buf: String,
}

impl RowFile {
    /// Opens `path` for appending (the rig created it, with its header).
    pub fn append(path: &Path) -> Result<Self, NodeError> {
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|source| NodeError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            file,
            path: path.to_path_buf(),
            buf: String::with_capacity(512),
        })
    }

    /// Formats one row with `row` and appends it.
    pub fn write<T>(&mut self, row: fn(&mut String, &T), value: &T) -> Result<(), NodeError> {
        self.buf.clear();
        row(&mut self.buf, value);
        self.file
            .write_all(self.buf.as_bytes())
            .map_err(|source| NodeError::Io {
                path: self.path.clone(),
                source,
            })
    }
}
