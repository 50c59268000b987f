#!/usr/bin/env python3
"""Unit tests of attitude_target.py without a rig: the payload checks (sizes, NaN, ranges,
orthonormality, bit sets), the encoding, and the law on cases with known answers.

    python3 services/link/python/test_attitude_target.py

(run by the e2e test `tests/tests/remote.rs`; standard library only, zenoh not needed).
"""

import importlib.util
import math
import os
import struct
import unittest

_spec = importlib.util.spec_from_file_location(
    "attitude_target", os.path.join(os.path.dirname(os.path.abspath(__file__)), "attitude_target.py"))
at = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(at)


def state_bytes(**over):
    """A valid PlantState (tick 7), with fields replaced by `over`."""
    c, s = math.cos(0.3), math.sin(0.3)
    f = {
        "header": (7, 7.0, 123, 7),
        "nav_polar": (6.778e6, 0.1, 0.0, 1.0, 7.6e3, 0.0),
        "r_eci_m": (6.778e6, 0.0, 0.0),
        "v_eci_m_s": (0.0, 7.6e3, 0.0),
        "mass_kg": (2400.0,),
        "dcm_body_eci": (c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0),
        "omega_b_rad_s": (1e-4, -2e-4, 3e-4),
        "inertia_kg_m2": (1200.0, 800.0, 800.0),
        "events": (0,),
        "flags": (0,),
        "thrust_on": (1,),
    }
    f.update(over)
    order = ["header", "nav_polar", "r_eci_m", "v_eci_m_s", "mass_kg", "dcm_body_eci", "omega_b_rad_s",
             "inertia_kg_m2", "events", "flags", "thrust_on"]
    return at.PLANT_STATE.pack(*[x for k in order for x in f[k]])


class Payloads(unittest.TestCase):
    def test_sizes_are_the_documented_ones(self):
        self.assertEqual(
            [at.PLANT_STATE.size, at.COMMAND.size, at.TORQUE.size, at.HEARTBEAT.size, at.RUN_CONTROL.size],
            [272, 8288, 72, 128, 96])

    def test_a_valid_state_decodes_with_the_documented_offsets(self):
        b = state_bytes()
        self.assertEqual(b[32:40], struct.pack("<d", 6.778e6))  # nav_polar[0] after the header
        s = at.State(b)
        self.assertEqual(s.header, (7, 7.0, 123, 7))
        self.assertEqual(s.omega, (1e-4, -2e-4, 3e-4))
        self.assertEqual(s.thrust_on, 1)

    def test_a_payload_of_another_size_is_refused(self):
        b = state_bytes()
        for bad in (b[:-1], b + b"\0", b""):
            with self.assertRaises(at.SizeError):
                at.State(bad)

    def test_each_kind_of_invalid_state_is_refused_with_its_reason(self):
        cases = [
            ({"omega_b_rad_s": (0.0, 0.0, math.nan)}, at.NON_FINITE),
            ({"omega_b_rad_s": (0.0, 0.0, math.inf)}, at.NON_FINITE),
            ({"omega_b_rad_s": (0.0, 11.0, 0.0)}, at.OUT_OF_RANGE),
            ({"mass_kg": (0.0,)}, at.OUT_OF_RANGE),
            ({"header": (7, -1.0, 0, 7)}, at.OUT_OF_RANGE),
            ({"dcm_body_eci": (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.001)}, at.NOT_ORTHONORMAL),
            ({"dcm_body_eci": (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0)}, at.NOT_ORTHONORMAL),
            ({"flags": (0x80,)}, at.UNKNOWN_VALUE),
            ({"flags": (at.THRUST_CUT_OFF,)}, at.INCONSISTENT),
            ({"r_eci_m": (0.0, 0.0, 0.0)}, at.INCONSISTENT),
        ]
        for over, reason in cases:
            with self.subTest(over=over):
                with self.assertRaises(at.Invalid) as e:
                    at.State(state_bytes(**over))
                self.assertEqual(e.exception.reason, reason, str(e.exception))
        with self.assertRaises(at.Invalid) as e:
            at.State(state_bytes(omega_b_rad_s=(0.0, 0.0, math.nan)))
        self.assertIn("hil::PlantState.omega_b_rad_s[2] = nan: non-finite", str(e.exception))

    def test_the_torque_command_is_encoded_at_its_offsets_and_checked(self):
        b = at.encode_torque(5, 5.0, 99, 4, (0.1, -0.2, 0.3), 2, 6)
        self.assertEqual(len(b), 72)
        self.assertEqual(struct.unpack("<QdQQ3dQQ", b), (5, 5.0, 99, 4, 0.1, -0.2, 0.3, 2, 6))
        with self.assertRaises(at.Invalid):
            at.encode_torque(5, 5.0, 99, 4, (math.nan, 0.0, 0.0), 2, 6)

    def test_the_command_interpolates_and_holds(self):
        n = 3
        alpha = [0.0, 1.0, 3.0] + [0.0] * (at.COMMAND_SAMPLES - n)
        beta = [0.0] * at.COMMAND_SAMPLES
        b = at.COMMAND.pack(0, 0.0, 0, 0, 0, 10.0, 30.0, 0.0, 0.1, 1e6, 0.0, n, 0, *alpha, *beta)
        c = at.Command(b)
        self.assertEqual(c.angles_at(5.0)[0], 0.0)
        self.assertEqual(c.angles_at(15.0)[0], 0.5)
        self.assertEqual(c.angles_at(25.0)[0], 2.0)
        self.assertEqual(c.angles_at(99.0)[0], 3.0)
        self.assertFalse(at.command_due(c, 29.0))
        self.assertTrue(at.command_due(c, 30.0))
        bad = bytearray(b)
        struct.pack_into("<d", bad, 96, math.nan)  # alpha_rad[0]
        with self.assertRaises(at.Invalid):
            at.Command(bytes(bad))


class Law(unittest.TestCase):
    def test_gains_are_eq_46_at_the_default_bounds(self):
        c = at.Controller({})
        self.assertEqual(c.kp, (0.5 * 0.03 * 0.03 * 1200.0, 0.5 * 0.03 * 0.03 * 800.0, 0.5 * 0.03 * 0.03 * 800.0))
        self.assertAlmostEqual(c.kd[0], 50.4, places=12)
        with self.assertRaises(ValueError):
            at.Controller({"zeta": 0.0})
        with self.assertRaises(ValueError):
            at.Controller({"gain": 1.0})

    def test_on_the_commanded_attitude_at_rest_the_torque_is_zero(self):
        ac, bc, xi, phi = 0.1, 0.02, 0.3, 0.0
        rc = at.commanded_attitude(ac, bc, xi, phi)
        dcm = tuple(x for row in rc for x in row)
        t, angle = at.Controller({}).step(dcm, (0.0, 0.0, 0.0), xi, phi, ac, bc)
        self.assertLess(max(abs(x) for x in t), 1e-12)
        self.assertLess(angle, 1e-7)

    def test_the_commanded_attitude_is_a_rotation_with_the_thrust_along_x(self):
        for ac, bc, xi, phi in [(0.1, 0.02, 0.3, 0.0), (0.0, math.pi / 2, 0.0, 0.0), (0.0, 0.0, 0.0, math.pi / 2)]:
            r = at.commanded_attitude(ac, bc, xi, phi)
            for i in range(3):
                for j in range(3):
                    self.assertAlmostEqual(at.dot(r[i], r[j]), 1.0 if i == j else 0.0, places=12)
            d = at.mat_t_vec(at.local_frame(xi, phi), at.thrust_direction_local(ac, bc))
            for k in range(3):
                self.assertAlmostEqual(r[0][k], d[k], places=15)

    def test_a_rotation_error_about_z_gives_the_pd_torque_and_saturates(self):
        # R rotated from R_c by θ about body z: error vector 2 sin θ ẑ (attitude docs),
        # torque −k_p 2 sin θ on z, saturated at 0.5 N m beyond.
        ac, bc, xi, phi = 0.0, 0.0, 0.0, 0.0
        rc = at.commanded_attitude(ac, bc, xi, phi)
        for theta in (0.01, 1.0):
            c, s = math.cos(theta), math.sin(theta)
            rz = ((c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0))
            r = tuple(tuple(sum(rz[i][k] * rc[k][j] for k in range(3)) for j in range(3)) for i in range(3))
            ctl = at.Controller({})
            t, angle = ctl.step(tuple(x for row in r for x in row), (0.0, 0.0, 0.0), xi, phi, ac, bc)
            want = max(-0.5, -ctl.kp[2] * 2.0 * math.sin(theta))
            self.assertAlmostEqual(t[2], want, places=12)
            self.assertAlmostEqual(angle, theta, places=12)
        self.assertEqual(ctl.saturated, [0, 0, 1])  # θ = 1: 2 k_p sin θ = 0.61 N m
        t, _ = ctl.step(tuple(x for row in rc for x in row), (0.0, 0.0, -0.1), xi, phi, ac, bc)
        self.assertEqual(t[2], 0.5)  # k_d ω = 3.36 N m, clipped
        self.assertEqual(ctl.saturated, [0, 0, 2])


class Session(unittest.TestCase):
    def test_the_session_reply_is_checked_against_its_hash(self):
        toml = b"[run]\ncontrol_period_s = 1.0\n"
        b = struct.pack("<QQQ", 42, at.fnv1a64(toml), len(toml)) + toml
        self.assertEqual(at.decode_session(b), (42, at.fnv1a64(toml), toml))
        bad = bytearray(b)
        bad[30] ^= 1
        with self.assertRaises(ValueError):
            at.decode_session(bytes(bad))
        with self.assertRaises(ValueError):
            at.decode_session(b[:10])
        self.assertEqual(at.fnv1a64(b""), 0xCBF29CE484222325)
        self.assertEqual(at.fnv1a64(b"a"), 0xAF63DC4C8601EC8C)


if __name__ == "__main__":
    unittest.main()
