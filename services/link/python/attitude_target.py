#!/usr/bin/env python3
"""The attitude role of the HIL rig on a target computer, in Python (issue 14, item 7).

A replacement for `hil-link serve --role attitude` plus the Rust `attitude` process, written
from docs/wire.md (sections 1-4 and 10) and from the formulas of services/attitude. It needs
only `eclipse-zenoh` (1.x) and the standard library:

    python3 attitude_target.py --connect tcp/RIG_HOST:7447

against a rig started with `rig run FILE --remote attitude --listen tcp/0.0.0.0:7447`.

What it does, in the order the Rust target side does it (services/link/src/serve.rs):

1. Opens a Zenoh session (peer, no scouting, link lease 1000 ms, 4 keep-alives per lease),
   connecting to the rig side (retried until it is there) or listening.
2. Asks `hil/v1/*/link/session/attitude` with this program's schema attribute as the
   payload. The rig side refuses another contract (its reply error names both attributes);
   this program refuses a rig whose reply key carries another attribute (exit 4, both named).
   The reply: run id, the FNV-1a 64 of `roles.toml` (checked here), `roles.toml`.
3. Reads `[attitude]` (gains from eq. 46, saturation, feedforward option) and `[run]` from
   that file, declares its liveliness token `link/alive/target/attitude`, watches the rig's
   (`link/alive/rig/attitude`), publishes a heartbeat every 100 ms and on state changes.
4. Waits for the Start of its run (run id and role-file hash checked; lockstep only), then
   per tick: PlantState(k) decoded from its 272 raw bytes and validated, the guidance command
   awaited when one is due (node::lockstep::command_due) and decoded from its 8288 bytes,
   (alpha, beta) = angles_at(t_k), the PD-RM step (eqs. 35-37, 42, 41), TorqueCommand(k)
   encoded (header tick, t_s of the state, CLOCK_MONOTONIC stamp, seq from 0) and put on
   `attitude/torque_cmd` with the 8-byte send stamp as attachment.
5. After the last tick (tick + 1 >= tick_end, or the cut-off) it beats `Stopping` until the
   rig's Stop or Abort, then puts its last report on `link/stats/attitude` with `last: true`
   (the rig side waits for it) and closes the session.

The arithmetic follows the Rust code operation by operation (nalgebra's 3x3 products sum
left to right, the cross product and norms as nalgebra writes them, the same libm sin, cos
and atan2 through CPython's math module), so in lockstep the torques are the Rust role's
bit for bit; see README, "A role on a target computer".

Exit codes are the rig's (node::exit): 0 stopped, 1 failure, 2 usage, 3 fault, 4 refused,
5 aborted, 143 signalled.
"""

import argparse
import collections
import json
import math
import os
import queue
import signal
import struct
import sys
import time
import tomllib

# ---------------------------------------------------------------------------------------
# The contract: schema attribute and layouts (docs/wire.md sections 1-3, 5)
# ---------------------------------------------------------------------------------------

# The wire contract this program was written against: `ipc_types::SCHEMA_ATTRIBUTE`
# (docs/wire.md section 5). The e2e test `a_python_target_...` checks it, and the layout
# below, against the Rust build.
SCHEMA = "hil/v1/e4f0b31f9c844100"
ROLE = "attitude"

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_FAULT, EXIT_REFUSED, EXIT_ABORTED = 0, 1, 2, 3, 4, 5
EXIT_SIGNALLED = 143

# (field name, struct code, count): little endian, no implicit padding (docs/wire.md §1).
HEADER_FIELDS = [("tick", "Q", 1), ("t_s", "d", 1), ("stamp_ns", "Q", 1), ("seq", "Q", 1)]
COMMAND_SAMPLES = 512
REJECT_REASONS = 6
LAYOUTS = {
    "hil::Header": HEADER_FIELDS,
    "hil::PlantState": [
        ("header", "H", 1),
        ("nav_polar", "d", 6),
        ("r_eci_m", "d", 3),
        ("v_eci_m_s", "d", 3),
        ("mass_kg", "d", 1),
        ("dcm_body_eci", "d", 9),
        ("omega_b_rad_s", "d", 3),
        ("inertia_kg_m2", "d", 3),
        ("events", "Q", 1),
        ("flags", "I", 1),
        ("thrust_on", "B", 1),
        ("reserved", "B", 3),
    ],
    "hil::GuidanceCommand": [
        ("header", "H", 1),
        ("interval_j", "Q", 1),
        ("t_start_s", "d", 1),
        ("t_end_s", "d", 1),
        ("tau_start", "d", 1),
        ("tau_end", "d", 1),
        ("tf_s", "d", 1),
        ("cutoff_t_s", "d", 1),
        ("n_samples", "I", 1),
        ("final_interval", "B", 1),
        ("reserved", "B", 3),
        ("alpha_rad", "d", COMMAND_SAMPLES),
        ("beta_rad", "d", COMMAND_SAMPLES),
    ],
    "hil::TorqueCommand": [
        ("header", "H", 1),
        ("torque_b_nm", "d", 3),
        ("interval_j", "Q", 1),
        ("events", "Q", 1),
    ],
    "hil::Heartbeat": [
        ("header", "H", 1),
        ("counter", "Q", 1),
        ("missed_deadlines", "Q", 1),
        ("lost_messages", "Q", 1),
        ("cpu_ns", "Q", 1),
        ("rt_misses", "Q", 1),
        ("rejected", "Q", REJECT_REASONS),
        ("pid", "I", 1),
        ("role", "B", 1),
        ("state", "B", 1),
        ("reserved", "B", 2),
    ],
    "hil::RunControl": [
        ("header", "H", 1),
        ("run_id", "Q", 1),
        ("scenario_hash", "Q", 1),
        ("tick_start", "Q", 1),
        ("tick_end", "Q", 1),
        ("control_period_s", "d", 1),
        ("time_scale", "d", 1),
        ("input_deadline_s", "d", 1),
        ("command", "B", 1),
        ("mode", "B", 1),
        ("reserved", "B", 6),
    ],
}
_SIZE = {"Q": 8, "d": 8, "I": 4, "B": 1, "H": 32}


def layout(type_name):
    """[(name, offset, size)] and the struct's size, from the field table."""
    out, off = [], 0
    for name, code, n in LAYOUTS[type_name]:
        size = _SIZE[code] * n
        out.append((name, off, size))
        off += size
    return out, off


def struct_format(type_name):
    """The `struct` format of a wire struct: the header expanded, reserved bytes as pad."""
    f = "<"
    for name, code, n in LAYOUTS[type_name]:
        if code == "H":
            f += "QdQQ"
        elif name == "reserved":
            f += f"{n}x"
        else:
            f += f"{n}{code}" if n > 1 else code
    return f


PLANT_STATE = struct.Struct(struct_format("hil::PlantState"))
COMMAND = struct.Struct(struct_format("hil::GuidanceCommand"))
TORQUE = struct.Struct(struct_format("hil::TorqueCommand"))
HEARTBEAT = struct.Struct(struct_format("hil::Heartbeat"))
RUN_CONTROL = struct.Struct(struct_format("hil::RunControl"))
for _t, _s in [
    ("hil::PlantState", PLANT_STATE),
    ("hil::GuidanceCommand", COMMAND),
    ("hil::TorqueCommand", TORQUE),
    ("hil::Heartbeat", HEARTBEAT),
    ("hil::RunControl", RUN_CONTROL),
]:
    assert _s.size == layout(_t)[1], _t

# Enums and bit sets (docs/wire.md §3.5, §3.6, §3.1).
ROLE_ATTITUDE = 3
STARTING, RUNNING, STOPPING, FAULTED = 1, 2, 3, 4
CMD_START, CMD_STOP, CMD_ABORT = 1, 2, 3
MODE_LOCKSTEP, MODE_REALTIME = 1, 2
PLANT_FLAGS_ALL = 0b1111
THRUST_CUT_OFF = 1

# Rejection reasons, index = docs/wire.md §4.
NON_FINITE, OUT_OF_RANGE, UNKNOWN_VALUE, NOT_ORTHONORMAL, INCONSISTENT, STALE = range(6)
REASON_NAMES = ["non-finite", "out of range", "unknown value", "not orthonormal", "inconsistent", "stale"]

# Bounds (ipc_types::limits, docs/wire.md §4).
R_MAX_M, SPEED_MAX_M_S, MASS_MAX_KG, INERTIA_MAX_KG_M2 = 1e9, 1e5, 1e5, 1e6
OMEGA_MAX_RAD_S, TORQUE_MAX_NM, DCM_TOL = 10.0, 100.0, 1e-6
THRUST_ANGLE_MAX_RAD, TIME_MAX_S, PERIOD_MAX_S, TIME_SCALE_MAX = math.tau, 1e9, 1e4, 1e6

HEARTBEAT_PERIOD_S = 0.1
STATS_EVERY_S = 1.0
LEASE_MS = 1000
FAULT_LINGER_S = 5.0
STOP_WAIT_MAX_S = 30.0


def mono_ns():
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def log(msg):
    print(f"attitude_target.py: {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------
# Validation (docs/wire.md §4): the first failing field, in declaration order
# ---------------------------------------------------------------------------------------


class Invalid(Exception):
    """A payload that failed validation: `reason` is the index of docs/wire.md §4."""

    def __init__(self, type_name, field, value, reason, expected):
        super().__init__(f"invalid {type_name}.{field} = {value}: {REASON_NAMES[reason]}, expected {expected}")
        self.reason = reason


class SizeError(Exception):
    pass


def _finite(t, f, v):
    if not math.isfinite(v):
        raise Invalid(t, f, v, NON_FINITE, "a finite number")


def _within(t, f, v, lo, hi):
    _finite(t, f, v)
    if not (lo <= v <= hi):
        raise Invalid(t, f, v, OUT_OF_RANGE, f"a number in [{lo:g}, {hi:g}]")


def _above_up_to(t, f, v, lo, hi):
    _finite(t, f, v)
    if not (lo < v <= hi):
        raise Invalid(t, f, v, OUT_OF_RANGE, f"a number in ({lo:g}, {hi:g}]")


def _each_within(t, f, vs, bound):
    for i, v in enumerate(vs):
        _within(t, f"{f}[{i}]", v, -bound, bound)


def _header(t, h):
    _within(t, "header.t_s", h[1], 0.0, TIME_MAX_S)


def validate_state(s):
    t = "hil::PlantState"
    _header(t, s.header)
    n = s.nav_polar
    _above_up_to(t, "nav_polar.r_m", n[0], 0.0, R_MAX_M)
    _finite(t, "nav_polar.xi_rad", n[1])
    _within(t, "nav_polar.phi_rad", n[2], -math.pi / 2, math.pi / 2)
    for k, name in [(3, "v_r_m_s"), (4, "v_t_m_s"), (5, "v_n_m_s")]:
        _within(t, f"nav_polar.{name}", n[k], -SPEED_MAX_M_S, SPEED_MAX_M_S)
    _each_within(t, "r_eci_m", s.r_eci_m, R_MAX_M)
    r2 = s.r_eci_m[0] * s.r_eci_m[0] + s.r_eci_m[1] * s.r_eci_m[1] + s.r_eci_m[2] * s.r_eci_m[2]
    if r2 <= 0.0:
        raise Invalid(t, "r_eci_m", math.sqrt(r2), INCONSISTENT, "|r_eci_m| > 0")
    _each_within(t, "v_eci_m_s", s.v_eci_m_s, SPEED_MAX_M_S)
    _above_up_to(t, "mass_kg", s.mass_kg, 0.0, MASS_MAX_KG)
    m = s.dcm
    for i, v in enumerate(m):
        _finite(t, f"dcm_body_eci[{i}]", v)
    worst = 0.0
    for i in range(3):
        for j in range(3):
            dot = m[3 * i] * m[3 * j] + m[3 * i + 1] * m[3 * j + 1] + m[3 * i + 2] * m[3 * j + 2]
            worst = max(worst, abs(dot - (1.0 if i == j else 0.0)))
    det = (
        m[0] * (m[4] * m[8] - m[5] * m[7])
        - m[1] * (m[3] * m[8] - m[5] * m[6])
        + m[2] * (m[3] * m[7] - m[4] * m[6])
    )
    worst = max(worst, abs(det - 1.0))
    if not worst <= DCM_TOL:
        raise Invalid(t, "dcm_body_eci", worst, NOT_ORTHONORMAL, f"a rotation within {DCM_TOL:g}")
    _each_within(t, "omega_b_rad_s", s.omega, OMEGA_MAX_RAD_S)
    for i, v in enumerate(s.inertia):
        _above_up_to(t, f"inertia_kg_m2[{i}]", v, 0.0, INERTIA_MAX_KG_M2)
    if s.flags & ~PLANT_FLAGS_ALL:
        raise Invalid(t, "flags", s.flags, UNKNOWN_VALUE, f"bits within {PLANT_FLAGS_ALL:#b}")
    if s.thrust_on > 1:
        raise Invalid(t, "thrust_on", s.thrust_on, OUT_OF_RANGE, "0 or 1")
    if s.thrust_on == 1 and s.flags & THRUST_CUT_OFF:
        raise Invalid(t, "thrust_on", 1, INCONSISTENT, "thrust_on = 0 once THRUST_CUT_OFF is set")


def validate_command(c):
    t = "hil::GuidanceCommand"
    _header(t, c.header)
    _within(t, "t_start_s", c.t_start_s, 0.0, TIME_MAX_S)
    _within(t, "t_end_s", c.t_end_s, 0.0, TIME_MAX_S)
    if c.t_end_s <= c.t_start_s:
        raise Invalid(t, "t_end_s", c.t_end_s, INCONSISTENT, "t_end_s > t_start_s")
    _within(t, "tau_start", c.tau_start, 0.0, 1.0)
    _within(t, "tau_end", c.tau_end, 0.0, 1.0)
    if c.tau_end < c.tau_start:
        raise Invalid(t, "tau_end", c.tau_end, INCONSISTENT, "tau_end >= tau_start")
    _above_up_to(t, "tf_s", c.tf_s, 0.0, TIME_MAX_S)
    if not (1 <= c.n_samples <= COMMAND_SAMPLES):
        raise Invalid(t, "n_samples", c.n_samples, OUT_OF_RANGE, f"an integer in [1, {COMMAND_SAMPLES}]")
    if c.final_interval > 1:
        raise Invalid(t, "final_interval", c.final_interval, OUT_OF_RANGE, "0 or 1")
    _finite(t, "cutoff_t_s", c.cutoff_t_s)
    if c.final_interval == 1:
        if c.cutoff_t_s < c.t_start_s or c.cutoff_t_s > c.t_end_s:
            raise Invalid(t, "cutoff_t_s", c.cutoff_t_s, INCONSISTENT, "t_start_s <= cutoff_t_s <= t_end_s")
    elif c.cutoff_t_s != 0.0:
        raise Invalid(t, "cutoff_t_s", c.cutoff_t_s, INCONSISTENT, "0 unless final_interval = 1")
    _each_within(t, "alpha_rad", c.alpha, THRUST_ANGLE_MAX_RAD)
    _each_within(t, "beta_rad", c.beta, THRUST_ANGLE_MAX_RAD)


def validate_control(c):
    t = "hil::RunControl"
    _header(t, c["header"])
    if c["tick_end"] < c["tick_start"]:
        raise Invalid(t, "tick_end", c["tick_end"], INCONSISTENT, "tick_end >= tick_start")
    _above_up_to(t, "control_period_s", c["control_period_s"], 0.0, PERIOD_MAX_S)
    _above_up_to(t, "input_deadline_s", c["input_deadline_s"], 0.0, PERIOD_MAX_S)
    if c["command"] not in (CMD_START, CMD_STOP, CMD_ABORT):
        raise Invalid(t, "command", c["command"], UNKNOWN_VALUE, "a RunCommand (1, 2, 3)")
    if c["mode"] == MODE_REALTIME:
        _above_up_to(t, "time_scale", c["time_scale"], 0.0, TIME_SCALE_MAX)
    elif c["mode"] == MODE_LOCKSTEP:
        if c["time_scale"] != 0.0:
            raise Invalid(t, "time_scale", c["time_scale"], INCONSISTENT, "0 in lockstep")
    else:
        raise Invalid(t, "mode", c["mode"], UNKNOWN_VALUE, "a RunMode (1, 2)")


# ---------------------------------------------------------------------------------------
# Decoding and encoding the raw payloads
# ---------------------------------------------------------------------------------------


class State:
    """The fields of a PlantState the role reads (and the rest, for validation)."""

    __slots__ = ("header", "nav_polar", "r_eci_m", "v_eci_m_s", "mass_kg", "dcm", "omega",
                 "inertia", "events", "flags", "thrust_on")

    def __init__(self, b):
        if len(b) != PLANT_STATE.size:
            raise SizeError(f"hil::PlantState: {len(b)} bytes, expected {PLANT_STATE.size}")
        v = PLANT_STATE.unpack(b)
        self.header = v[0:4]
        self.nav_polar = v[4:10]
        self.r_eci_m = v[10:13]
        self.v_eci_m_s = v[13:16]
        self.mass_kg = v[16]
        self.dcm = v[17:26]
        self.omega = v[26:29]
        self.inertia = v[29:32]
        self.events, self.flags, self.thrust_on = v[32], v[33], v[34]
        validate_state(self)


class Command:
    """A GuidanceCommand: the window and the samples in use."""

    __slots__ = ("header", "interval_j", "t_start_s", "t_end_s", "tau_start", "tau_end", "tf_s",
                 "cutoff_t_s", "n_samples", "final_interval", "alpha", "beta")

    def __init__(self, b):
        if len(b) != COMMAND.size:
            raise SizeError(f"hil::GuidanceCommand: {len(b)} bytes, expected {COMMAND.size}")
        v = COMMAND.unpack(b)
        self.header = v[0:4]
        (self.interval_j, self.t_start_s, self.t_end_s, self.tau_start, self.tau_end, self.tf_s,
         self.cutoff_t_s, self.n_samples, self.final_interval) = v[4:13]
        self.alpha = v[13:13 + COMMAND_SAMPLES]
        self.beta = v[13 + COMMAND_SAMPLES:13 + 2 * COMMAND_SAMPLES]
        validate_command(self)

    def angles_at(self, t_s):
        """GuidanceCommand::angles_at: linear interpolation between the samples, held outside."""
        n = min(max(self.n_samples, 1), COMMAND_SAMPLES)
        t0, t1 = self.t_start_s, self.t_end_s
        a, b = self.alpha, self.beta
        degenerate = math.isnan(t0) or math.isnan(t1) or t1 <= t0
        if n == 1 or degenerate or t_s <= t0:
            return a[0], b[0]
        if t_s >= t1:
            return a[n - 1], b[n - 1]
        u = (t_s - t0) * (float(n - 1) / (t1 - t0))
        k = min(int(u) if u >= 0.0 else 0, n - 2)
        w = u - float(k)
        if w > 1.0:
            w = 1.0
        return a[k] + w * (a[k + 1] - a[k]), b[k] + w * (b[k + 1] - b[k])

    def step_dt(self, t_s, period_s):
        """GuidanceCommand::step_dt: (step, this tick's step ends at the cut-off)."""
        if self.final_interval != 0 and t_s + period_s >= self.cutoff_t_s:
            return max(self.cutoff_t_s - t_s, 0.0), True
        return period_s, False


def decode_control(b):
    if len(b) != RUN_CONTROL.size:
        raise SizeError(f"hil::RunControl: {len(b)} bytes, expected {RUN_CONTROL.size}")
    v = RUN_CONTROL.unpack(b)
    keys = ["run_id", "scenario_hash", "tick_start", "tick_end", "control_period_s", "time_scale",
            "input_deadline_s", "command", "mode"]
    c = dict(zip(keys, v[4:]))
    c["header"] = v[0:4]
    c["raw"] = bytes(b)
    validate_control(c)
    return c


def encode_torque(tick, t_s, stamp_ns, seq, torque, interval_j, events):
    for i, x in enumerate(torque):
        _within("hil::TorqueCommand", f"torque_b_nm[{i}]", x, -TORQUE_MAX_NM, TORQUE_MAX_NM)
    _within("hil::TorqueCommand", "header.t_s", t_s, 0.0, TIME_MAX_S)
    return TORQUE.pack(tick, t_s, stamp_ns, seq, torque[0], torque[1], torque[2], interval_j, events)


def command_due(cmd, t_s):
    """node::lockstep::command_due: none yet, or the current one is not final and t >= t_end."""
    if cmd is None:
        return True
    return cmd.final_interval == 0 and t_s >= cmd.t_end_s


# ---------------------------------------------------------------------------------------
# The PD-RM law (services/attitude, paper eqs. 35-37, 41-42, 46), as the Rust code computes it
# ---------------------------------------------------------------------------------------
#
# Matrices are tuples of rows. Every product is written out in nalgebra's order: element
# (i, j) of A*B is (A[i][0]*B[0][j] + A[i][1]*B[1][j]) + A[i][2]*B[2][j] (gemm column by
# column, each an axpy over the columns of A, starting from the first term), a norm is
# sqrt((x*x + y*y) + z*z), a cross product is nalgebra's `cross`. IEEE-754 doubles give the
# same bits for the same operations in the same order; sin, cos, atan2 and sqrt are the C
# library's in both.

DEGENERATE_SIN = 1e-9
FEEDFORWARD_MAX_RATE_RAD_S = 0.0113


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(v):
    return math.sqrt(0.0 + (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def mul_abt(a, b):
    """A * Bᵀ: element (i, k) = Σ_j A[i][j] B[k][j]."""
    return tuple(tuple(a[i][0] * b[k][0] + a[i][1] * b[k][1] + a[i][2] * b[k][2] for k in range(3)) for i in range(3))


def mat_vec(a, v):
    return tuple(a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2] for i in range(3))


def mat_t_vec(a, v):
    """Aᵀ v: element i = Σ_j A[j][i] v[j]."""
    return tuple(a[0][i] * v[0] + a[1][i] * v[1] + a[2][i] * v[2] for i in range(3))


def trace(e):
    return ((0.0 + e[0][0]) + e[1][1]) + e[2][2]


def local_frame(xi, phi):
    """frames::local_frame: rows r̂, t̂, n̂ in ECI (paper eq. 2)."""
    sx, cx = math.sin(xi), math.cos(xi)
    sp, cp = math.sin(phi), math.cos(phi)
    return ((cp * cx, cp * sx, sp), (-sx, cx, 0.0), (-sp * cx, -sp * sx, cp))


def thrust_direction_local(alpha, beta):
    sa, ca = math.sin(alpha), math.cos(alpha)
    sb, cb = math.sin(beta), math.cos(beta)
    return (cb * sa, cb * ca, sb)


def commanded_attitude(alpha_c, beta_c, xi, phi):
    """attitude::commanded_attitude, eqs. 35-37 with the degenerate fallbacks."""
    l = local_frame(xi, phi)
    x = mat_t_vec(l, thrust_direction_local(alpha_c, beta_c))
    z_raw = cross((0.0, 0.0, 1.0), x)
    z_norm = norm(z_raw)
    if z_norm > DEGENERATE_SIN:
        z = (z_raw[0] / z_norm, z_raw[1] / z_norm, z_raw[2] / z_norm)
    else:
        nadir = (-l[0][0], -l[0][1], -l[0][2])
        d = dot(x, nadir)
        z_nadir = (nadir[0] - x[0] * d, nadir[1] - x[1] * d, nadir[2] - x[2] * d)
        n = norm(z_nadir)
        if n > DEGENERATE_SIN:
            z = (z_nadir[0] / n, z_nadir[1] / n, z_nadir[2] / n)
        else:
            c1 = (1.0, 0.0, 0.0)
            d = dot(x, c1)
            z_c1 = (c1[0] - x[0] * d, c1[1] - x[1] * d, c1[2] - x[2] * d)
            n = norm(z_c1)
            z = (z_c1[0] / n, z_c1[1] / n, z_c1[2] / n)
    y = cross(z, x)
    return (x, y, z)


def principal_angle(ra, rb):
    e = mul_abt(ra, rb)
    cos = 0.5 * (trace(e) - 1.0)
    sin_v = (e[1][2] - e[2][1], e[2][0] - e[0][2], e[0][1] - e[1][0])
    return math.atan2(0.5 * norm(sin_v), cos)


def commanded_rate_body(prev, cur, r, h):
    """attitude::commanded_rate_body (rate feedforward option)."""
    e = mul_abt(cur, prev)
    v = ((e[1][2] - e[2][1]) * 0.5, (e[2][0] - e[0][2]) * 0.5, (e[0][1] - e[1][0]) * 0.5)
    s = norm(v)
    angle = math.atan2(s, 0.5 * (trace(e) - 1.0))
    if s > 0.0:
        f = angle / (s * h)
        w_c = (v[0] * f, v[1] * f, v[2] * f)
    else:
        w_c = (0.0, 0.0, 0.0)
    if norm(w_c) > FEEDFORWARD_MAX_RATE_RAD_S:
        return (0.0, 0.0, 0.0)
    return mat_vec(mul_abt(r, cur), w_c)


ATTITUDE_DEFAULTS = {
    "omega_n_rad_s": 0.03,
    "zeta": 0.7,
    "inertia_max_kg_m2": [1200.0, 800.0, 800.0],
    "max_torque_nm": 0.5,
    "control_period_s": 1.0,
    "rate_feedforward": False,
}


class Controller:
    """attitude::Controller: gains of eq. 46, one step per tick."""

    def __init__(self, cfg):
        unknown = set(cfg) - set(ATTITUDE_DEFAULTS)
        if unknown:
            raise ValueError(f"[attitude]: unknown keys {sorted(unknown)}")
        c = dict(ATTITUDE_DEFAULTS, **cfg)
        wn, zeta, imax = float(c["omega_n_rad_s"]), float(c["zeta"]), [float(x) for x in c["inertia_max_kg_m2"]]
        checks = [
            ("omega_n_rad_s", wn, 0.0 < wn <= 1.0),
            ("zeta", zeta, 0.0 < zeta <= 10.0),
            ("max_torque_nm", c["max_torque_nm"], 0.0 < c["max_torque_nm"] <= 1000.0),
            ("control_period_s", c["control_period_s"], 1e-3 <= c["control_period_s"] <= 60.0),
        ] + [("inertia_max_kg_m2", i, 0.0 < i <= 1e6) for i in imax]
        for name, v, ok in checks:
            if not ok:
                raise ValueError(f"[attitude] {name} = {v} out of range")
        if len(imax) != 3:
            raise ValueError("[attitude] inertia_max_kg_m2: three values")
        # Eq. 46: k_p = ω_n² Ī / 2, k_d = 2 ζ ω_n Ī (evaluated as ((0.5·ω)·ω)·I, ((2·ζ)·ω)·I).
        self.kp = tuple(0.5 * wn * wn * i for i in imax)
        self.kd = tuple(2.0 * zeta * wn * i for i in imax)
        self.max_torque = float(c["max_torque_nm"])
        self.h = float(c["control_period_s"])
        self.feedforward = bool(c["rate_feedforward"])
        self.prev_cmd = None
        self.ticks = 0
        self.saturated = [0, 0, 0]
        self.invalid = 0

    def step(self, dcm, omega, xi, phi, alpha_c, beta_c):
        """(torque after eq. 41, principal angle): eqs. 35-37, 42, 41."""
        self.ticks += 1
        r = (dcm[0:3], dcm[3:6], dcm[6:9])
        rc = commanded_attitude(alpha_c, beta_c, xi, phi)
        if self.feedforward:
            w_c = (0.0, 0.0, 0.0) if self.prev_cmd is None else commanded_rate_body(self.prev_cmd, rc, r, self.h)
            self.prev_cmd = rc
            w = (omega[0] - w_c[0], omega[1] - w_c[1], omega[2] - w_c[2])
        else:
            w = omega
        e = mul_abt(rc, r)  # E = R_c Rᵀ
        v = (e[2][1] - e[1][2], e[0][2] - e[2][0], e[1][0] - e[0][1])
        kp, kd = self.kp, self.kd
        unsat = (-kp[0] * v[0] - kd[0] * w[0], -kp[1] * v[1] - kd[1] * w[1], -kp[2] * v[2] - kd[2] * w[2])
        angle = principal_angle(r, rc)
        if not (all(math.isfinite(t) for t in unsat) and math.isfinite(angle)):
            self.invalid += 1
            return (0.0, 0.0, 0.0), angle
        m = self.max_torque
        out = []
        for i, t in enumerate(unsat):
            if t > m:
                self.saturated[i] += 1
                t = m
            elif t < -m:
                self.saturated[i] += 1
                t = -m
            out.append(t)
        return tuple(out), angle


# ---------------------------------------------------------------------------------------
# The session and the run
# ---------------------------------------------------------------------------------------


def fnv1a64(b):
    h = 0xCBF29CE484222325
    for x in b:
        h = ((h ^ x) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def decode_session(b):
    """link::keys::SessionInfo::decode: run id, role-file hash, length, roles.toml, files."""
    if len(b) < 24:
        raise ValueError(f"session reply of {len(b)} bytes: truncated")
    run_id, roles_hash, n = struct.unpack_from("<QQQ", b, 0)
    if len(b) < 24 + n:
        raise ValueError("session reply shorter than its role file")
    roles = bytes(b[24:24 + n])
    h = fnv1a64(roles)
    if h != roles_hash:
        raise ValueError(f"role file damaged on the way: hash {h:016x}, announced {roles_hash:016x}")
    return run_id, roles_hash, roles


class Fault(Exception):
    """A fault of the role: the line goes to stderr and the rig (link/fault/attitude)."""


class Stopped(Exception):
    def __init__(self, code):
        super().__init__(code)
        self.code = code


def zenoh_config(zenoh, args):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    c.insert_json5("transport/link/tx/keep_alive", "4")
    if args.connect:
        c.insert_json5("connect/endpoints", json.dumps([args.connect]))
        c.insert_json5("connect/timeout_ms", "-1")
        c.insert_json5("connect/exit_on_failure", "false")
    else:
        c.insert_json5("listen/endpoints", json.dumps([args.listen]))
    return c


class Target:
    def __init__(self, zenoh, args):
        self.z = zenoh
        self.args = args
        self.schema = args.schema
        self.q = queue.SimpleQueue()
        self.pid = os.getpid()
        self.state = STARTING
        self.tick, self.t_s = 0, 0.0
        self.counter = 0
        self.missed_deadlines = 0
        self.lost_messages = 0
        self.rejected = [0] * REJECT_REASONS  # what this process rejected (heartbeats)
        self.link_size = 0  # link-level rejections (the stats report)
        self.link_invalid = [0] * REJECT_REASONS
        self.warned = set()
        self.latency_us = []  # rig -> target, tick topics
        self.cpu0 = None
        self.last_beat = None
        self.last_stats = time.monotonic()
        self.rig_seen = False
        self.signalled = False
        self.compute_ns = []
        # Inputs that arrived before the Start: across the link the order between keys is
        # not kept (the rig side may forward state(0) before the Start it follows), so they
        # wait here, as they would in an iceoryx2 subscriber's buffer.
        self.backlog = collections.deque()

    # -- Zenoh callbacks: hand everything to the main thread ----------------------------

    def _on(self, kind):
        def cb(sample):
            now = mono_ns()
            stamp = None
            a = sample.attachment
            if a is not None:
                ab = a.to_bytes()
                if len(ab) == 8:
                    stamp = int.from_bytes(ab, "little")
            self.q.put((kind, sample.payload.to_bytes(), stamp, now))
        return cb

    def _on_peer(self, sample):
        self.q.put(("peer", sample.kind == self.z.SampleKind.PUT, None, mono_ns()))

    def key(self, rest):
        return f"{self.schema}/{rest}"

    # -- Reports --------------------------------------------------------------------------

    def beat(self):
        now = mono_ns()
        cpu = 0 if self.cpu0 is None else time.process_time_ns() - self.cpu0
        hb = HEARTBEAT.pack(self.tick, self.t_s, now, self.counter, self.counter, self.missed_deadlines,
                            self.lost_messages, cpu, 0, *self.rejected, self.pid, ROLE_ATTITUDE, self.state)
        self.pub_hb.put(hb)
        self.counter += 1
        self.last_beat = now

    def beat_if_due(self):
        if self.last_beat is None or mono_ns() - self.last_beat >= int(HEARTBEAT_PERIOD_S * 1e9):
            self.beat()
        if time.monotonic() - self.last_stats >= STATS_EVERY_S:
            self.put_stats(False)

    def set_state(self, s):
        if s != self.state:
            self.state = s
            self.beat()

    def put_stats(self, last):
        self.last_stats = time.monotonic()
        lat = sorted(self.latency_us)
        n = len(lat)

        def q(p):
            return lat[max(0, math.ceil(p * n) - 1)] if n else 0.0

        s = {
            "to_target": {"count": n, "p50": q(0.5), "p99": q(0.99), "max": lat[-1] if n else 0.0},
            "rejected": {"size": self.link_size, "invalid": self.link_invalid},
            "pid": self.pid,
            "last": last,
        }
        self.pub_stats.put(json.dumps(s).encode())

    def reject(self, topic, e):
        if isinstance(e, SizeError):
            self.link_size += 1
            slot = "size"
        else:
            self.link_invalid[e.reason] += 1
            self.rejected[e.reason] += 1
            slot = e.reason
        if (topic, slot) not in self.warned:
            self.warned.add((topic, slot))
            log(f"rejected a payload on {topic} from the link: {e} (counted; further ones of this kind are counted only)")

    # -- The event pump -------------------------------------------------------------------

    def next_event(self, timeout_s):
        """The next decoded event, or None after `timeout_s` (heartbeats kept going)."""
        if self.backlog:
            return self.backlog.popleft()
        end = time.monotonic() + timeout_s
        while True:
            if self.signalled:
                raise Stopped(EXIT_SIGNALLED)
            self.beat_if_due()
            left = end - time.monotonic()
            if left <= 0:
                return None
            try:
                kind, b, stamp, now = self.q.get(timeout=min(left, HEARTBEAT_PERIOD_S))
            except queue.Empty:
                continue
            if kind == "peer":
                if b:
                    self.rig_seen = True
                    continue
                return ("rig_gone", None)
            try:
                if kind == "state":
                    m = State(b)
                elif kind == "command":
                    m = Command(b)
                else:
                    m = decode_control(b)
            except (SizeError, Invalid) as e:
                self.reject({"state": "hil/plant/state", "command": "hil/guidance/command",
                             "control": "hil/rig/control"}[kind], e)
                continue
            if stamp is not None and kind != "control":
                self.latency_us.append((now - stamp) * 1e-3)
            if self.args.verbose:
                log(f"event {kind} {getattr(m, 'header', None) or m['header']}")
            return (kind, m)

    # -- The run --------------------------------------------------------------------------

    def open(self):
        z = self.z
        a = self.args
        self.session = z.open(zenoh_config(z, a))
        log(f"asking the rig side on {a.connect or a.listen} for the run (up to {a.start_timeout_s} s)")
        reply = None
        t0 = time.monotonic()
        while time.monotonic() - t0 < a.start_timeout_s and reply is None and not self.signalled:
            tried = time.monotonic()
            for r in self.session.get(f"hil/v1/*/link/session/{ROLE}", payload=self.schema.encode(), timeout=1.0):
                reply = r
                break
            if reply is None:
                time.sleep(max(0.0, min(0.2, 1.0 - (time.monotonic() - tried))))
        if reply is None:
            if self.signalled:
                raise SystemExit(EXIT_SIGNALLED)
            raise SystemExit(self._line(
                EXIT_FAILURE, f"no rig side answered for {ROLE} on {a.connect or a.listen} within {a.start_timeout_s} s"))
        if reply.ok is None:
            raise SystemExit(self._line(EXIT_REFUSED, f"the rig side {reply.err.payload.to_bytes().decode(errors='replace')}"))
        key = str(reply.ok.key_expr)
        theirs = "/".join(key.split("/")[:3])
        if theirs != self.schema:
            raise SystemExit(self._line(
                EXIT_REFUSED,
                f"refused the rig: it runs the wire contract {theirs}, this target {self.schema} (this program's layout is not the rig's)"))
        try:
            self.run_id, self.roles_hash, roles = decode_session(reply.ok.payload.to_bytes())
            self.file = tomllib.loads(roles.decode())
        except (ValueError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise SystemExit(self._line(EXIT_REFUSED, f"session: {e}"))
        if self.file.get("segment"):
            raise SystemExit(self._line(EXIT_REFUSED, "the role file holds a [segment]: this target flies whole runs only"))
        if self.file.get("events", {}).get("list"):
            raise SystemExit(self._line(EXIT_REFUSED, "the role file scripts [[event]]s: this target does not apply them"))
        if a.work_dir:
            os.makedirs(a.work_dir, exist_ok=True)
            with open(os.path.join(a.work_dir, "roles.toml"), "wb") as f:
                f.write(roles)
        try:
            self.ctl = Controller(self.file.get("attitude", {}))
        except (ValueError, TypeError) as e:
            raise SystemExit(self._line(EXIT_REFUSED, str(e)))
        self.dt = float(self.file["run"]["control_period_s"])
        log(f"run {self.run_id:016x}, role file hash {self.roles_hash:016x}; gains k_p {self.ctl.kp} N m, "
            f"k_d {self.ctl.kd} N m s, saturation {self.ctl.max_torque} N m, feedforward {self.ctl.feedforward}")

        s = self.session
        opts = dict(congestion_control=z.CongestionControl.BLOCK, priority=z.Priority.REAL_TIME, express=True)
        self.pub_torque = s.declare_publisher(self.key("attitude/torque_cmd"), **opts)
        self.pub_hb = s.declare_publisher(self.key("attitude/heartbeat"), **opts)
        self.pub_stats = s.declare_publisher(self.key(f"link/stats/{ROLE}"), **opts)
        self.pub_fault = s.declare_publisher(self.key(f"link/fault/{ROLE}"), **opts)
        self.subs = [
            s.declare_subscriber(self.key("plant/state"), self._on("state")),
            s.declare_subscriber(self.key("guidance/command"), self._on("command")),
            s.declare_subscriber(self.key("rig/control"), self._on("control")),
            s.liveliness().declare_subscriber(self.key(f"link/alive/rig/{ROLE}"), self._on_peer, history=True),
        ]
        self.token = s.liveliness().declare_token(self.key(f"link/alive/target/{ROLE}"))

    def _line(self, code, msg):
        log(f"{ROLE}: {msg}")
        return code

    def await_start(self):
        t0 = time.monotonic()
        held = []
        try:
            return self._await_start(t0, held)
        finally:
            self.backlog.extend(held)

    def _await_start(self, t0, held):
        while True:
            left = self.args.start_timeout_s - (time.monotonic() - t0)
            if left <= 0:
                raise Fault(f"no Start from the rig within {self.args.start_timeout_s} s")
            ev = self.next_event(left)
            if ev is None:
                continue
            kind, m = ev
            if kind == "rig_gone":
                raise Stopped(self._line(EXIT_ABORTED, "the rig side left before the Start"))
            if kind != "control":
                held.append(ev)
                continue
            if m["run_id"] != self.run_id:
                continue
            if m["command"] == CMD_START:
                if m["scenario_hash"] != self.roles_hash:
                    raise Stopped(self._line(EXIT_REFUSED, f"refusing the rig's Start: run {self.run_id} was started with "
                                                           f"role file hash {m['scenario_hash']:016x}, this process loaded {self.roles_hash:016x}"))
                if m["mode"] != MODE_LOCKSTEP:
                    raise Stopped(self._line(EXIT_REFUSED, "refusing the rig's Start: real time; this target flies lockstep only"))
                return m
            raise Stopped(EXIT_OK if m["command"] == CMD_STOP else EXIT_ABORTED)

    def control(self, m):
        """Stop or Abort of this run ends the role; Starts (the link's repetition) are ignored."""
        if m["run_id"] == self.run_id and m["command"] in (CMD_STOP, CMD_ABORT):
            raise Stopped(EXIT_OK if m["command"] == CMD_STOP else EXIT_ABORTED)

    def lockstep(self, start):
        deadline_s = start["input_deadline_s"]
        tick_end = start["tick_end"]
        k = start["tick_start"]
        cmd = None
        pending = []  # commands received, not yet in force
        next_seq = None
        seq = 0
        first = True
        tl = self.args.torque_log
        logf = open(tl, "w") if tl else None
        if logf:
            logf.write("tick,t_s,mx_nm,my_nm,mz_nm,principal_angle_rad\n")

        def wait_for(what, tick, deadline):
            nonlocal next_seq
            t_wait = time.monotonic()
            while True:
                left = None if deadline is None else deadline - (time.monotonic() - t_wait)
                if left is not None and left <= 0:
                    self.missed_deadlines += 1
                    src = "hil/plant/state from plant" if what == "state" else "hil/guidance/command from guidance"
                    raise Fault(f"input deadline missed: no {src} for tick {tick} within {deadline} s")
                ev = self.next_event(HEARTBEAT_PERIOD_S if left is None else min(left, HEARTBEAT_PERIOD_S))
                if ev is None:
                    continue
                kind, m = ev
                if kind == "rig_gone":
                    raise Stopped(self._line(EXIT_ABORTED, "the rig side is gone: aborting"))
                if kind == "control":
                    self.control(m)
                    continue
                if kind == "command":
                    if cmd is not None and m.header[0] <= cmd.header[0]:
                        self.rejected[STALE] += 1  # the history replayed
                        continue
                    pending.append(m)
                    if what == "command":
                        return None
                    continue
                # a state
                h = m.header
                if next_seq is not None and h[3] > next_seq:
                    self.lost_messages += h[3] - next_seq
                next_seq = h[3] + 1
                if h[0] == tick and what == "state":
                    return m
                if h[0] < tick:
                    self.rejected[STALE] += 1
                    continue
                raise Fault(f"hil/plant/state: message for tick {h[0]} while waiting for tick {tick}")

        wall0 = time.monotonic()
        ticks = 0
        while True:
            s = wait_for("state", k, None if first else deadline_s)
            t0 = time.perf_counter_ns()
            t = s.header[1]
            due = command_due(cmd, t)
            if pending:
                got = pending.pop(0)
                if got.header[0] != k or not due:
                    raise Fault(f"guidance command for tick {got.header[0]} (interval {got.interval_j}) at tick {k}, where "
                                + ("one was due for this tick" if due else "none was due"))
                cmd = got
            elif due:
                t_w = time.perf_counter_ns()
                while not pending:
                    wait_for("command", k, deadline_s)
                t0 += time.perf_counter_ns() - t_w  # compute time without the wait
                got = pending.pop(0)
                if got.header[0] != k:
                    raise Fault(f"guidance command for tick {got.header[0]} (interval {got.interval_j}) at tick {k}, where one was due for this tick")
                cmd = got
            if cmd is None:
                raise Fault(f"no guidance command in force at tick {k}")
            alpha_c, beta_c = cmd.angles_at(t)
            torque, angle = self.ctl.step(s.dcm, s.omega, s.nav_polar[1], s.nav_polar[2], alpha_c, beta_c)
            try:
                payload = encode_torque(k, t, mono_ns(), seq, torque, cmd.interval_j, s.events)
            except Invalid as e:
                raise Fault(f"publishing: {e}")
            self.pub_torque.put(payload, attachment=mono_ns().to_bytes(8, "little"))
            self.compute_ns.append(time.perf_counter_ns() - t0)
            seq += 1
            ticks += 1
            if logf:
                logf.write(f"{k},{t!r},{torque[0]!r},{torque[1]!r},{torque[2]!r},{angle!r}\n")
            self.tick, self.t_s = k, t
            first = False
            _, cutoff = cmd.step_dt(t, self.dt)
            last = cutoff or k + 1 >= tick_end
            k += 1
            if last:
                break
        wall = time.monotonic() - wall0
        if logf:
            logf.close()
        c = sorted(self.compute_ns)
        log(f"{ticks} ticks in {wall:.3f} s ({wall / max(ticks, 1) * 1e6:.1f} us/tick wall); this process's work per tick "
            f"(decode, law, encode, put) p50 {c[len(c) // 2] / 1e3:.1f} us, p99 {c[int(len(c) * 0.99)] / 1e3:.1f} us; "
            f"saturated ticks {self.ctl.saturated}")
        # Finished: Stopping until the rig's Stop (node::process::wait_for_stop).
        self.set_state(STOPPING)
        t0 = time.monotonic()
        while time.monotonic() - t0 < STOP_WAIT_MAX_S:
            ev = self.next_event(HEARTBEAT_PERIOD_S)
            if ev is None:
                continue
            kind, m = ev
            if kind == "control":
                self.control(m)
            elif kind == "rig_gone":
                return EXIT_OK
        return EXIT_OK

    def fault(self, line):
        """Reports a fault: one line, sent before the first Faulted heartbeat, then Faulted
        heartbeats until the rig's Stop/Abort (or FAULT_LINGER_S)."""
        line = f"{ROLE}: fault at tick {self.tick}: {line}"
        log(line)
        self.pub_fault.put((line + "\n").encode())
        self.state = FAULTED
        self.beat()
        t0 = time.monotonic()
        try:
            while time.monotonic() - t0 < FAULT_LINGER_S:
                ev = self.next_event(HEARTBEAT_PERIOD_S)
                if ev and ev[0] == "control":
                    self.control(ev[1])
                elif ev and ev[0] == "rig_gone":
                    break
        except Stopped:
            pass
        return EXIT_FAULT

    def run(self):
        try:
            self.open()
        except SystemExit as e:
            return e.code
        code = EXIT_OK
        try:
            self.beat()
            start = self.await_start()
            self.cpu0 = time.process_time_ns()
            self.set_state(RUNNING)
            code = self.lockstep(start)
        except Stopped as s:
            code = s.code
        except Fault as f:
            code = self.fault(str(f))
        if self.state not in (FAULTED, STOPPING):
            self.set_state(STOPPING)
        # The last report (the rig side waits for it), then the session closes.
        self.put_stats(True)
        time.sleep(0.05)
        for sub in self.subs:
            sub.undeclare()
        self.token.undeclare()
        self.session.close()
        return code


def print_layout():
    out = {"schema": SCHEMA, "types": {}}
    for t in LAYOUTS:
        fields, size = layout(t)
        out["types"][t] = {"size": size, "fields": [list(f) for f in fields]}
    print(json.dumps(out))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--connect", help="the rig side's endpoint, tcp/HOST:PORT")
    g.add_argument("--listen", help="listen on tcp/HOST:PORT for the rig side")
    p.add_argument("--start-timeout-s", type=float, default=60.0, help="how long to wait for the rig side and its Start")
    p.add_argument("--schema", default=SCHEMA, help="the schema attribute to present (default: this program's contract)")
    p.add_argument("--torque-log", help="write every tick's torque command (and pointing error) to this CSV")
    p.add_argument("--work-dir", help="keep a copy of the rig's roles.toml here")
    p.add_argument("--verbose", action="store_true", help="log every message received (header: tick, t_s, stamp, seq)")
    p.add_argument("--print-layout", action="store_true", help="print the layouts this program encodes and decodes, as JSON, and exit")
    a = p.parse_args()
    if a.print_layout:
        print_layout()
        return EXIT_OK
    if not (a.connect or a.listen):
        p.error("give --connect ENDPOINT or --listen ENDPOINT")
    for e in [a.connect or a.listen]:
        host, _, port = e.removeprefix("tcp/").rpartition(":")
        if not e.startswith("tcp/") or not host or not port.isdigit():
            p.error(f"endpoint `{e}`: expected tcp/HOST:PORT")
    try:
        import zenoh
    except ImportError as e:
        log(f"the Python package eclipse-zenoh is missing ({e}): pip install eclipse-zenoh==1.10.2")
        return EXIT_FAILURE
    t = Target(zenoh, a)

    def on_signal(*_):
        t.signalled = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return t.run()


if __name__ == "__main__":
    sys.exit(main())
