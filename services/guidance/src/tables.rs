//! Guidance tables: the nominal and the VTD-NOG gains of one mission, computed once,
//! stored in a versioned, checksummed binary file keyed by a hash of the mission
//! parameters and the solver settings, and reused while valid.
//!
//! File layout (little-endian): magic `b"VTDNOGT\0"`, format version `u32`, key `u64`,
//! payload length `u64`, payload FNV-1a-64 checksum `u64`, payload (bincode of
//! [`GuidanceTables`]). A stale (other version), foreign (other key) or corrupt (bad magic,
//! length, checksum or decode) file is reported in one line and recomputed.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ipc_types::schema::{fnv1a64, FNV_OFFSET_BASIS};
use nalgebra::{SymmetricEigen, Vector6};
use serde::{Deserialize, Serialize};

use crate::dynamics::{Model, SweepMatrices};
use crate::hermite::HermiteTable;
use crate::mission::{MissionParams, Units};
use crate::nominal::{self, default_guess, Extremal, ShootingError, ShootingOptions};
use crate::ode::{OdeError, Tolerances};
use crate::sweep::{self, Classical, Gains};
use ipc_types::range::{InvalidValue, Range};

/// Version of the file layout and of the table contents; bump on any change.
pub const FORMAT_VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"VTDNOGT\0";
const HEADER_LEN: usize = 8 + 4 + 8 + 8 + 8;

/// Solver settings that shape the tables (part of the cache key).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableOptions {
    /// [-] table nodes per orbital revolution (cubic Hermite), in [16, 4096]; default 128.
    pub nodes_per_rev: usize,
    /// [-] switch between classical and modified sweep, τ in (0.5, 1); default 0.99 (paper).
    pub tau_sw: f64,
    /// [-] integrator tolerance of the nominal, in (1e-15, 1e-6); default 1e-13.
    pub nominal_tol: f64,
    /// [-] integrator tolerance of the sweep (relative), in (1e-15, 1e-6); default 1e-10.
    pub sweep_rtol: f64,
}

impl Default for TableOptions {
    fn default() -> Self {
        Self {
            nodes_per_rev: 128,
            tau_sw: 0.99,
            nominal_tol: 1e-13,
            sweep_rtol: 1e-10,
        }
    }
}

impl TableOptions {
    /// Checks every value against the range of its field doc; the error names the key.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        Range::closed(16.0, 4096.0).check_int("nodes_per_rev", self.nodes_per_rev as u64)?;
        Range::open(0.5, 1.0).check("tau_sw", self.tau_sw)?;
        let tol = Range::open(1e-15, 1e-6);
        tol.check("nominal_tol", self.nominal_tol)?;
        tol.check("sweep_rtol", self.sweep_rtol)
    }
}

/// Figures of merit recorded when the tables were computed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableStats {
    /// Revolutions of the nominal, (ξ_f − ξ_0)/2π.
    pub revolutions: f64,
    /// Largest scaled (canonical) terminal residual of the nominal.
    pub bvp_residual: f64,
    /// Newton iterations of the nominal.
    pub iterations: usize,
    /// H_t(t_f) after costate scaling (−1).
    pub ht_final: f64,
    /// Smallest eigenvalue of H_uu over the table nodes (canonical).
    pub huu_min: f64,
    /// Largest |Ŝ| entry over [0, τ_sw] (canonical).
    pub gain_max_abs: f64,
    /// Largest |Ŝ| entry over (τ_sw, τ_last], from the classical quantities (canonical).
    pub gain_max_abs_final: f64,
    /// τ_last = 1 − (3 min)/t_f, the last full fine sampling interval's start.
    pub tau_last: f64,
    /// Largest asymmetry |Ŝ − Ŝᵀ| / max|Ŝ| over the modified table.
    pub s_hat_asymmetry: f64,
    /// Wall time to compute [s].
    pub compute_s: f64,
}

/// Everything the online guidance needs, for one mission.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuidanceTables {
    /// Mission parameters the tables were computed for.
    pub params: MissionParams,
    /// Solver settings.
    pub options: TableOptions,
    /// Canonical units.
    pub units: Units,
    /// Nominal t_f* [TU].
    pub tf: f64,
    /// Initial state (canonical).
    pub x0: [f64; 6],
    /// Initial costates, scaled to H_t(t_f) = −1.
    pub lam0: [f64; 6],
    /// `[x, λ]` against τ.
    pub nominal: HermiteTable,
    /// Classical sweep on [τ_sw, 1].
    pub classical: HermiteTable,
    /// Ŝ, W, γ on [0, τ_sw].
    pub modified: HermiteTable,
    /// Figures of merit.
    pub stats: TableStats,
}

/// Why tables could not be computed or loaded.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// Invalid mission parameters or table options.
    #[error("mission: {0}")]
    Mission(#[from] InvalidValue),
    /// The nominal did not converge.
    #[error("nominal: {0}")]
    Shooting(#[from] ShootingError),
    /// The sweep integration failed.
    #[error("sweep: {0}")]
    Ode(#[from] OdeError),
    /// File I/O.
    #[error("{path}: {err}")]
    Io {
        /// File concerned.
        path: PathBuf,
        /// OS error.
        err: std::io::Error,
    },
    /// A file that is not a valid table for this key.
    #[error("{path}: {why}")]
    Invalid {
        /// File concerned.
        path: PathBuf,
        /// One-line reason.
        why: String,
    },
}

/// A nominal point at τ: state, costates (canonical) and optimal control.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NominalPoint {
    /// Polar state (canonical).
    pub x: Vector6<f64>,
    /// Costates (scaled).
    pub lam: Vector6<f64>,
    /// Optimal control [α, β] [rad].
    pub u: [f64; 2],
}

/// Cache key of a mission + solver settings + format version.
pub fn cache_key(params: &MissionParams, options: &TableOptions) -> u64 {
    let mut bytes = Vec::with_capacity(64);
    bytes.extend_from_slice(&params.hash().to_le_bytes());
    bytes.extend_from_slice(&(options.nodes_per_rev as u64).to_le_bytes());
    for v in [options.tau_sw, options.nominal_tol, options.sweep_rtol] {
        bytes.extend_from_slice(&v.to_bits().to_le_bytes());
    }
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    fnv1a64(FNV_OFFSET_BASIS, &bytes)
}

/// Work limits of a shooting solve ([`GuidanceTables::compute_from_limited`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShootLimits {
    /// Newton iterations allowed.
    pub max_iter: usize,
    /// Integrator steps allowed per canonical time unit of t_f (∞: no limit).
    pub max_steps_per_tu: f64,
    /// Converged when the largest scaled terminal residual is below this.
    pub residual_tol: f64,
}

impl ShootLimits {
    /// The shooting options of these limits at integrator tolerance `ode_tol`.
    pub fn shooting_options(&self, ode_tol: f64) -> ShootingOptions {
        ShootingOptions {
            ode_tol,
            max_iter: self.max_iter,
            max_steps_per_tu: self.max_steps_per_tu,
            residual_tol: self.residual_tol,
            ..ShootingOptions::default()
        }
    }
}

impl GuidanceTables {
    /// Solves the nominal and runs the sweep from scratch.
    pub fn compute(params: &MissionParams, options: &TableOptions) -> Result<Self, TableError> {
        params.validate()?;
        let model = params.model();
        let x0 = [1.0, 0.0, 0.0, 0.0, (model.mu / 1.0f64).sqrt(), 0.0];
        let guess = default_guess(&model, &x0);
        let tf_guess = params.rocket_equation_tf_s() / params.units().tu_s;
        Self::compute_from(params, options, &x0, &guess, tf_guess)
    }

    /// Tables of the minimum-time transfer from an arbitrary initial polar state `x0`
    /// (canonical units of `params`), Newton started from `lam_guess` (any scale, λ₅ < 0)
    /// and `tf_guess` [TU]. Used by the online re-planning from a mid-course state (with
    /// `params.n0_m_s2` set to the thrust acceleration at that time).
    pub fn compute_from(
        params: &MissionParams,
        options: &TableOptions,
        x0: &[f64; 6],
        lam_guess: &[f64; 6],
        tf_guess: f64,
    ) -> Result<Self, TableError> {
        let limits = ShootLimits {
            max_iter: ShootingOptions::default().max_iter,
            max_steps_per_tu: f64::INFINITY,
            residual_tol: ShootingOptions::default().residual_tol,
        };
        Self::compute_from_limited(params, options, x0, lam_guess, tf_guess, limits)
    }

    /// [`Self::compute_from`] with limits on the shooting's work (an online re-plan has a
    /// time budget; the result does not depend on the limits when Newton converges within
    /// them).
    pub fn compute_from_limited(
        params: &MissionParams,
        options: &TableOptions,
        x0: &[f64; 6],
        lam_guess: &[f64; 6],
        tf_guess: f64,
        limits: ShootLimits,
    ) -> Result<Self, TableError> {
        params.validate()?;
        let start = Instant::now();
        let units = params.units();
        let model = params.model();
        let x0 = *x0;
        let r_geo = params.r_geo_m / units.du_m;
        let shoot = limits.shooting_options(options.nominal_tol);
        let ext = nominal::solve(&model, &x0, r_geo, lam_guess, tf_guess, &shoot)?;
        let table = nominal::tabulate(&model, &ext, options.nodes_per_rev, options.nominal_tol)?;
        let tol = Tolerances {
            rtol: options.sweep_rtol,
            atol: options.sweep_rtol,
            ..Tolerances::uniform(1.0)
        };
        let mut sw_last_node = [0.0; 12];
        sw_last_node.copy_from_slice(table.node(table.len() - 1));
        let sw = sweep::run_sweep(&model, ext.tf, &table, options.tau_sw, tol)?;
        let mut tables = Self {
            params: *params,
            options: *options,
            units,
            tf: ext.tf,
            x0,
            lam0: ext.lam0,
            nominal: table,
            classical: sw.classical,
            modified: sw.modified,
            stats: TableStats {
                revolutions: ext.yf[1] / std::f64::consts::TAU,
                // The larger of Newton's residual and the residual of the stored (re-integrated)
                // path: the table is what the guidance uses.
                bvp_residual: ext.residual.max(
                    nominal::terminal_residual(&model, r_geo, &sw_last_node)
                        .iter()
                        .fold(0.0, |m: f64, v| m.max(v.abs())),
                ),
                iterations: ext.iterations,
                ht_final: ext.ht_final,
                huu_min: f64::INFINITY,
                gain_max_abs: 0.0,
                gain_max_abs_final: 0.0,
                tau_last: 1.0 - 180.0 / (ext.tf * units.tu_s),
                s_hat_asymmetry: 0.0,
                compute_s: 0.0,
            },
        };
        tables.fill_stats(&ext);
        tables.stats.compute_s = start.elapsed().as_secs_f64();
        Ok(tables)
    }

    fn fill_stats(&mut self, _ext: &Extremal) {
        let model = self.model();
        let mut huu_min = f64::INFINITY;
        for (i, &tau) in self.nominal.t.iter().enumerate() {
            let y = self.nominal.node(i);
            let x = Vector6::from_column_slice(&y[0..6]);
            let lam = Vector6::from_column_slice(&y[6..12]);
            let u = Model::optimal_control(&lam);
            let so = crate::dynamics::second_order(&model, &x, &lam, &u, self.tf, tau);
            let eig = SymmetricEigen::new(so.huu).eigenvalues;
            huu_min = huu_min.min(eig.min());
        }
        let mut gmax: f64 = 0.0;
        let mut asym: f64 = 0.0;
        for i in 0..self.modified.len() {
            let g = Gains::unpack(self.modified.node(i));
            let m = g.s_hat.amax();
            gmax = gmax.max(m);
            asym = asym.max((g.s_hat - g.s_hat.transpose()).amax() / m.max(1e-300));
        }
        let mut gfin: f64 = 0.0;
        for i in 0..self.classical.len() {
            let tau = self.classical.t[i];
            if tau <= self.stats.tau_last {
                if let Some(g) = Classical::unpack(self.classical.node(i)).gains() {
                    gfin = gfin.max(g.s_hat.amax());
                }
            }
        }
        self.stats.huu_min = huu_min;
        self.stats.gain_max_abs = gmax;
        self.stats.gain_max_abs_final = gfin;
        self.stats.s_hat_asymmetry = asym;
    }

    /// The guidance model (canonical units).
    pub fn model(&self) -> Model {
        self.params.model()
    }

    /// Nominal t_f* [s].
    pub fn tf_s(&self) -> f64 {
        self.tf * self.units.tu_s
    }

    /// Nominal state, costates and control at τ (allocation-free).
    pub fn nominal_at(&self, tau: f64) -> NominalPoint {
        let mut y = [0.0; 12];
        self.nominal.eval_into(tau, &mut y);
        let x = Vector6::from_column_slice(&y[0..6]);
        let lam = Vector6::from_column_slice(&y[6..12]);
        NominalPoint {
            x,
            lam,
            u: Model::optimal_control(&lam),
        }
    }

    /// Sweep matrices A..F and feedback pieces at τ.
    pub fn sweep_matrices_at(&self, tau: f64) -> SweepMatrices {
        sweep::sweep_matrices_at(&self.model(), self.tf, &self.nominal, tau)
    }

    /// VTD-NOG gains at τ ∈ [0, 1): from the modified table on [0, τ_sw], from the
    /// classical quantities at the exact τ beyond (docs/vtd-nog.md §8: Ŝ and W grow like
    /// 1/(1 − τ) there, the classical quantities stay smooth). `None` only at τ = 1, where
    /// V is singular.
    pub fn gains_at(&self, tau: f64) -> Option<Gains> {
        if tau <= self.options.tau_sw {
            let mut y = [0.0; sweep::MODIFIED_DIM];
            self.modified.eval_into(tau, &mut y);
            Some(Gains::unpack(&y))
        } else {
            self.classical_gains(tau)
        }
    }

    /// Gains from the classical quantities interpolated at τ (None at τ = 1).
    pub fn classical_gains(&self, tau: f64) -> Option<Gains> {
        let mut y = [0.0; sweep::CLASSICAL_DIM];
        self.classical.eval_into(tau, &mut y);
        Classical::unpack(&y).gains()
    }

    /// Classical sweep quantities at τ ∈ [τ_sw, 1].
    pub fn classical_at(&self, tau: f64) -> Classical {
        let mut y = [0.0; sweep::CLASSICAL_DIM];
        self.classical.eval_into(tau, &mut y);
        Classical::unpack(&y)
    }

    /// Interpolation error of the nominal table against the integrator: at `samples`
    /// interval midpoints spread over [0, 1], the state and costates integrated from the
    /// preceding node (tolerance 1e-13) are compared with the Hermite interpolant.
    pub fn interpolation_error(&self, samples: usize) -> InterpolationError {
        let model = self.model();
        let n = self.nominal.len();
        let mut out = InterpolationError {
            r_m: 0.0,
            v_m_s: 0.0,
            lam_rel: 0.0,
        };
        for k in 0..samples.max(1) {
            let i = (k * (n - 2)) / samples.max(1).saturating_sub(1).max(1);
            let (ta, tb) = (self.nominal.t[i], self.nominal.t[i + 1]);
            let tm = 0.5 * (ta + tb);
            let mut y0 = [0.0; 12];
            y0.copy_from_slice(self.nominal.node(i));
            let mut f = |t: f64, y: &nominal::Augmented, d: &mut nominal::Augmented| {
                nominal::augmented_rhs(&model, t, y, d)
            };
            let mut st =
                crate::ode::Dopri5::new(&mut f, ta * self.tf, y0, 1e-4, Tolerances::uniform(1e-13));
            if st.advance_to(&mut f, tm * self.tf).is_err() {
                continue;
            }
            let mut yi = [0.0; 12];
            self.nominal.eval_into(tm, &mut yi);
            let y = &st.y;
            let dr = (y[0] - yi[0]).abs() + y[0] * ((y[1] - yi[1]).abs() + (y[2] - yi[2]).abs());
            let dv = (3..6).map(|j| (y[j] - yi[j]).abs()).fold(0.0, f64::max);
            let lam_norm = (6..12).map(|j| y[j] * y[j]).sum::<f64>().sqrt();
            let dl = (6..12).map(|j| (y[j] - yi[j]).abs()).fold(0.0, f64::max) / lam_norm;
            out.r_m = out.r_m.max(dr * self.units.du_m);
            out.v_m_s = out.v_m_s.max(dv * self.units.vu_m_s());
            out.lam_rel = out.lam_rel.max(dl);
        }
        out
    }

    /// Serialises to the file format described in the module docs.
    pub fn to_bytes(&self) -> Vec<u8> {
        let payload = bincode::serialize(self).unwrap_or_default();
        let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&cache_key(&self.params, &self.options).to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&fnv1a64(FNV_OFFSET_BASIS, &payload).to_le_bytes());
        out.extend_from_slice(&payload);
        out
    }

    /// Parses [`Self::to_bytes`]'s format, requiring `expected_key`; `path` only names the
    /// file in errors.
    pub fn from_bytes(bytes: &[u8], expected_key: u64, path: &Path) -> Result<Self, TableError> {
        let invalid = |why: String| TableError::Invalid {
            path: path.to_path_buf(),
            why,
        };
        if bytes.len() < HEADER_LEN || &bytes[0..8] != MAGIC {
            return Err(invalid(
                "not a guidance table file (bad magic or truncated header)".into(),
            ));
        }
        let rd_u64 = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap_or([0; 8]));
        let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap_or([0; 4]));
        if version != FORMAT_VERSION {
            return Err(invalid(format!(
                "stale table format version {version} (this build reads {FORMAT_VERSION})"
            )));
        }
        let key = rd_u64(12);
        if key != expected_key {
            return Err(invalid(format!(
                "foreign table: key {key:016x} does not match the mission's key {expected_key:016x}"
            )));
        }
        let len = rd_u64(20) as usize;
        let sum = rd_u64(28);
        let payload = &bytes[HEADER_LEN..];
        if payload.len() != len {
            return Err(invalid(format!(
                "corrupt table: payload is {} bytes, header says {len}",
                payload.len()
            )));
        }
        if fnv1a64(FNV_OFFSET_BASIS, payload) != sum {
            return Err(invalid("corrupt table: checksum mismatch".into()));
        }
        let t: Self =
            bincode::deserialize(payload).map_err(|e| invalid(format!("corrupt table: {e}")))?;
        if cache_key(&t.params, &t.options) != expected_key {
            return Err(invalid(
                "corrupt table: contents do not match the header key".into(),
            ));
        }
        Ok(t)
    }
}

/// Largest table interpolation errors found by [`GuidanceTables::interpolation_error`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InterpolationError {
    /// Position [m] (radial plus along-track and cross-track arcs).
    pub r_m: f64,
    /// Velocity component [m/s].
    pub v_m_s: f64,
    /// Costate, relative to |λ|.
    pub lam_rel: f64,
}

/// How [`load_or_compute`] obtained the tables.
#[derive(Clone, Debug, PartialEq)]
pub enum CacheOutcome {
    /// A valid file was read.
    Hit,
    /// Computed; `reason` says why an existing file was not used (None: there was none).
    Miss {
        /// One-line reason an existing file was rejected.
        reason: Option<String>,
    },
}

/// Path of the table file of a mission in `cache_dir`.
pub fn cache_path(cache_dir: &Path, params: &MissionParams, options: &TableOptions) -> PathBuf {
    cache_dir.join(format!("vtdnog-{:016x}.bin", cache_key(params, options)))
}

/// Loads the tables from `cache_dir` when a valid file exists, otherwise computes and
/// writes them (atomically: temporary file + rename).
pub fn load_or_compute(
    cache_dir: &Path,
    params: &MissionParams,
    options: &TableOptions,
) -> Result<(GuidanceTables, CacheOutcome, PathBuf), TableError> {
    let path = cache_path(cache_dir, params, options);
    let key = cache_key(params, options);
    let mut reason = None;
    match fs::read(&path) {
        Ok(bytes) => match GuidanceTables::from_bytes(&bytes, key, &path) {
            Ok(t) => return Ok((t, CacheOutcome::Hit, path)),
            Err(e) => reason = Some(e.to_string()),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => reason = Some(format!("{}: {e}", path.display())),
    }
    let tables = GuidanceTables::compute(params, options)?;
    write_atomic(&path, &tables.to_bytes())?;
    Ok((tables, CacheOutcome::Miss { reason }, path))
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TableError> {
    let io = |err| TableError::Io {
        path: path.to_path_buf(),
        err,
    };
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).map_err(io)?;
    }
    // Unique per process and per call: two threads of one process (parallel tests) that
    // compute the same tables must not share a temporary file (one would rename it away
    // under the other).
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = path.with_extension(format!("tmp{}-{n}", std::process::id()));
    let mut f = fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    fs::rename(&tmp, path).map_err(io)?;
    Ok(())
}

#[cfg(test)]
mod key_tests {
    //! Truth: the former local FNV-1a copies of this crate (frozen here) and the key of the
    //! default mission with the default settings, `4cc999d2ae829252`, the name of the GP
    //! scenario's table file before the copies were replaced; it was also reproduced from
    //! the FNV-1a definition outside Rust.

    use super::*;

    /// The former `tables::fnv1a`, verbatim.
    fn frozen_fnv1a(bytes: &[u8]) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        h
    }

    /// The former `MissionParams::hash`, verbatim.
    fn frozen_mission_hash(p: &MissionParams) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for v in [
            p.mu_m3_s2,
            p.n0_m_s2,
            p.c_m_s,
            p.r_earth_m,
            p.leo_altitude_m,
            p.r_geo_m,
        ] {
            for b in v.to_bits().to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        h
    }

    #[test]
    fn default_keys_are_unchanged() {
        let p = MissionParams::default();
        assert_eq!(p.hash(), 0x6859_ebd0_d7bd_3066);
        assert_eq!(
            cache_key(&p, &TableOptions::default()),
            0x4cc9_99d2_ae82_9252
        );
    }

    #[test]
    fn canonical_hash_equals_the_former_copies() {
        let mut s: u64 = 1;
        let mut next = || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            s
        };
        for len in 0..300 {
            let bytes: Vec<u8> = (0..len).map(|_| (next() >> 56) as u8).collect();
            assert_eq!(fnv1a64(FNV_OFFSET_BASIS, &bytes), frozen_fnv1a(&bytes));
        }
        for _ in 0..300 {
            let mut v = || f64::from_bits(next());
            let p = MissionParams {
                mu_m3_s2: v(),
                n0_m_s2: v(),
                c_m_s: v(),
                r_earth_m: v(),
                leo_altitude_m: v(),
                r_geo_m: v(),
            };
            assert_eq!(p.hash(), frozen_mission_hash(&p));
        }
    }
}
