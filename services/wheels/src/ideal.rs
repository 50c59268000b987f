//! The paper's actuator: per-axis saturation of the requested body torque (eq. 41), no wheel
//! dynamics and no stored momentum ("the effect of the reaction wheel assembly can be
//! neglected", section "Attitude dynamics").

use crate::{
    WheelModel, WheelOutput, WheelsError, FAULT_INVALID_COMMAND, FAULT_INVALID_STEP, LIMIT_CLIP,
    N_WHEELS,
};
use ipc_types::range::Range;
use serde::{Deserialize, Serialize};

/// Parameters of [`IdealWheels`] (scenario section `[wheels.ideal]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdealConfig {
    /// [N m] per-axis bound `M̄_c` of eq. 41, in (0, 100]. Default 0.5 (the paper's
    /// `M̄_cx = M̄_cy = M̄_cz = 0.5 N m`).
    pub max_torque_nm: f64,
}

impl Default for IdealConfig {
    fn default() -> Self {
        Self { max_torque_nm: 0.5 }
    }
}

impl IdealConfig {
    /// Checks the parameters against the ranges of their field docs (keys `ideal.*`).
    pub fn validate(&self) -> Result<(), WheelsError> {
        Range::open_closed(0.0, 100.0)
            .unit("N m")
            .check("max_torque_nm", self.max_torque_nm)
            .map_err(|e| e.within("ideal").into())
    }
}

/// Eq. 41 per body axis; `h_w = 0`.
#[derive(Debug, Clone)]
pub struct IdealWheels {
    config: IdealConfig,
}

impl IdealWheels {
    /// Validates `config`.
    pub fn new(config: IdealConfig) -> Result<Self, WheelsError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration in use.
    pub fn config(&self) -> &IdealConfig {
        &self.config
    }
}

impl WheelModel for IdealWheels {
    fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; N_WHEELS]) -> WheelOutput {
        let mut out = WheelOutput::default();
        if !(dt_s.is_finite() && dt_s > 0.0) {
            out.fault_bits |= FAULT_INVALID_STEP;
            return out;
        }
        let m = self.config.max_torque_nm;
        for (i, &req) in torque_request_b_nm.iter().enumerate() {
            let req = if req.is_finite() {
                req
            } else {
                out.fault_bits |= FAULT_INVALID_COMMAND;
                0.0
            };
            let sat = req.clamp(-m, m);
            if sat != req {
                out.saturated_mask |= 1 << i;
                out.limit_flags[i] |= LIMIT_CLIP;
            }
            out.torque_b_nm[i] = sat;
        }
        out
    }

    fn clear_faults(&mut self) {}

    fn reset(&mut self) {}

    fn wheel_momentum_nms(&self) -> [f64; N_WHEELS] {
        [0.0; N_WHEELS]
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // parallel per-axis arrays read clearer indexed
mod tests {
    use super::*;

    #[test]
    fn saturates_each_axis_at_the_bound_and_stores_no_momentum() {
        // Truth: eq. 41 (sat at ±M̄, identity inside), h_w = 0.
        let mut w = IdealWheels::new(IdealConfig::default()).unwrap();
        let m = IdealConfig::default().max_torque_nm;
        for &req in &[
            [0.0, 0.0, 0.0],
            [0.49, -0.5, 0.5],
            [0.51, -3.0, 1e9],
            [-0.2, 0.3, -0.6],
        ] {
            let out = w.step(1.0, req);
            for i in 0..3 {
                let expect = if req[i] > m {
                    m
                } else if req[i] < -m {
                    -m
                } else {
                    req[i]
                };
                assert_eq!(out.torque_b_nm[i], expect);
                assert_eq!(out.saturated_mask & (1 << i) != 0, req[i].abs() > m);
            }
            assert_eq!(out.wheel_momentum_nms, [0.0; 3]);
            assert_eq!(out.fault_bits, 0);
        }
        let mut w = IdealWheels::new(IdealConfig { max_torque_nm: 0.1 }).unwrap();
        assert_eq!(
            w.step(1.0, [0.2, 0.0, -0.05]).torque_b_nm,
            [0.1, 0.0, -0.05]
        );
    }

    #[test]
    fn invalid_inputs_give_zero_torque_and_a_fault_bit() {
        let mut w = IdealWheels::new(IdealConfig::default()).unwrap();
        let out = w.step(1.0, [f64::NAN, 0.1, 0.0]);
        assert_eq!(out.torque_b_nm, [0.0, 0.1, 0.0]);
        assert_ne!(out.fault_bits & FAULT_INVALID_COMMAND, 0);
        let out = w.step(0.0, [0.1, 0.1, 0.1]);
        assert_eq!(out.torque_b_nm, [0.0; 3]);
        assert_ne!(out.fault_bits & FAULT_INVALID_STEP, 0);
    }
}
