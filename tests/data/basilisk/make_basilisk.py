"""Telemetry from an independent simulator: Basilisk 2.12 (PyPI ``bsk``, the ``validation`` extra).

An Earth-pointing reaction-wheel spacecraft, simulated and controlled by Basilisk's own
modules: ``spacecraft`` (rigid hub, Earth point-mass gravity), ``reactionWheelStateEffector``
(three Honeywell HR16 wheels on the body axes), ``simpleNav``, ``hillPoint`` guidance with
``attTrackingError`` (the Hill frame rotated to the toolkit's LVLH: z to nadir, y opposite the
orbit normal), ``mrpFeedback`` and ``rwMotorTorque``. Sensors:

- ``imuSensor``: angle increments ``DRFramePlatform`` (rad, body = platform) at 10 Hz with a
  bias (``senRotBias``, a seeded random walk updated every ``BIAS_STEP_S``) and white rate noise
  (``PMatrixGyro`` with a zero propagation matrix: an angle random walk sigma_v);
- case ``lvlh``: horizon/sun-like roll, pitch, yaw (3-2-1 of B relative to LVLH) at 1 Hz from
  Basilisk's attitude and orbit, plus seeded white noise (Basilisk has no horizon sensor);
- case ``star``: ``starTracker`` quaternion ``qInrtl2Case`` (B relative to ECI, scalar first)
  at 1 Hz with white noise (``PMatrix``, zero propagation matrix);
- GPS-like ECI r and v at 1 Hz from the spacecraft state plus seeded white noise;
- truth at 10 Hz: ``sigma_BN`` (MRP), ``omega_BN_B``, the IMU bias.

Two orbits that differ from the paper's (500 km, 95.3 deg): ``lvlh`` 700 km at 98.2 deg and
``star`` 420 km at 51.6 deg, each 3.1 orbits. Each run writes the full table (Parquet, tens of
MB, not committed) and a 200 s slice committed next to this script. Rerun (about a minute per
case on one core)::

    pip install -e '.[validation]'
    python tests/data/basilisk/make_basilisk.py --out recordings/basilisk   # both cases

then import and replay the full tables as tests/data/README.md shows.
"""

from __future__ import annotations

import argparse
import calendar
from pathlib import Path

import numpy as np
import polars as pl

HERE = Path(__file__).resolve().parent
DT_S = 0.1  # dynamics, flight software and IMU period
SENSOR_EVERY = 10  # attitude sensors and GPS at 1 Hz
BIAS_STEP_S = 10.0
SLICE_S = 200.0
MU = 3.986004418e14
R_EARTH = 6378137.0
GPS_EPOCH_UNIX_S = 315964800
GPS_MINUS_UTC_S = 18  # since 2017-01-01 (IERS Bulletin C 52)

#: gyro: sigma_v (rad/sqrt(s)) as white rate noise of sigma_v / sqrt(dt) per sample; bias
#: random walk sigma_u (rad/s^1.5) from BIAS0 (rad/s)
SIGMA_V = 7.27e-6
SIGMA_U = 2.0e-9
BIAS0 = np.radians([3.0e-6, -2.0e-6, 4.0e-6])  # the paper scenario's initial bias (deg/s)
CASES = {
    "lvlh": {
        "altitude_m": 700e3,
        "inclination_deg": 98.2,
        "raan_deg": 40.0,
        "sigma_deg": (0.0667, 0.1, 0.0333),  # horizon roll, pitch; sun yaw
        "epoch": (2027, 3, 1, 12, 0, 0),
        "seed": 21,
    },
    "star": {
        "altitude_m": 420e3,
        "inclination_deg": 51.6,
        "raan_deg": 120.0,
        "sigma_deg": (0.002, 0.002, 0.002),  # star tracker, per body axis
        "epoch": (2026, 10, 1, 0, 0, 0),
        "seed": 22,
    },
}
GPS_SIGMA_M, GPS_SIGMA_M_S = 2.0, 0.02


def lvlh_dcm(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C_LN (rows: LVLH axes in ECI): z = -r_hat, y = -h_hat, x = y x z."""
    z = -r / np.linalg.norm(r, axis=-1, keepdims=True)
    h = np.cross(r, v)
    y = -h / np.linalg.norm(h, axis=-1, keepdims=True)
    return np.stack([np.cross(y, z), y, z], axis=-2)


def euler321(c: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of the passive DCM C = R1(roll) R2(pitch) R3(yaw)."""
    return np.column_stack(
        [
            np.arctan2(c[:, 1, 2], c[:, 2, 2]),
            -np.arcsin(np.clip(c[:, 0, 2], -1, 1)),
            np.arctan2(c[:, 0, 1], c[:, 0, 0]),
        ]
    )


def simulate(case: str, orbits: float = 3.1) -> pl.DataFrame:
    from Basilisk.architecture import messaging
    from Basilisk.fswAlgorithms import attTrackingError, hillPoint, mrpFeedback, rwMotorTorque
    from Basilisk.simulation import (
        imuSensor,
        reactionWheelStateEffector,
        simpleNav,
        spacecraft,
        starTracker,
    )
    from Basilisk.utilities import RigidBodyKinematics as rbk
    from Basilisk.utilities import (
        SimulationBaseClass,
        macros,
        orbitalMotion,
        simIncludeGravBody,
        simIncludeRW,
    )

    cfg = CASES[case]
    rng = np.random.default_rng(cfg["seed"])
    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dyn")
    proc.addTask(sim.CreateNewTask("task", macros.sec2nano(DT_S)))

    sc = spacecraft.Spacecraft()
    sc.ModelTag = "sc"
    inertia = [20.0, 0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0, 10.0]
    sc.hub.mHub = 150.0
    sc.hub.IHubPntBc_B = np.reshape(inertia, (3, 3)).tolist()
    grav = simIncludeGravBody.gravBodyFactory()
    earth = grav.createEarth()
    earth.isCentralBody = True
    earth.mu = MU
    grav.addBodiesTo(sc)

    oe = orbitalMotion.ClassicElements()
    oe.a = R_EARTH + cfg["altitude_m"]
    oe.e = 0.0
    oe.i = np.radians(cfg["inclination_deg"])
    oe.Omega = np.radians(cfg["raan_deg"])
    oe.omega = 0.0
    oe.f = np.radians(15.0)
    r0, v0 = orbitalMotion.elem2rv(MU, oe)
    r0, v0 = np.asarray(r0), np.asarray(v0)
    n = np.sqrt(MU / oe.a**3)
    sc.hub.r_CN_NInit = r0.reshape(3, 1).tolist()
    sc.hub.v_CN_NInit = v0.reshape(3, 1).tolist()
    # start 2 deg off LVLH on each axis, turning with LVLH (about -y at the orbit rate)
    e0 = np.radians([2.0, -2.0, 2.0])
    c_bl = rbk.euler3212C([e0[2], e0[1], e0[0]])
    c_bn = c_bl @ lvlh_dcm(r0, v0)
    sc.hub.sigma_BNInit = np.reshape(rbk.C2MRP(c_bn), (3, 1)).tolist()
    sc.hub.omega_BN_BInit = np.reshape(c_bl @ [0.0, -n, 0.0], (3, 1)).tolist()

    rw_factory = simIncludeRW.rwFactory()
    for axis, omega_rpm in (([1, 0, 0], 100.0), ([0, 1, 0], 200.0), ([0, 0, 1], 300.0)):
        rw_factory.create("Honeywell_HR16", axis, maxMomentum=50.0, Omega=omega_rpm)
    rw = reactionWheelStateEffector.ReactionWheelStateEffector()
    rw.ModelTag = "rw"
    rw_factory.addToSpacecraft(sc.ModelTag, rw, sc)
    sim.AddModelToTask("task", sc, 10)
    sim.AddModelToTask("task", rw, 9)

    nav = simpleNav.SimpleNav()
    nav.ModelTag = "nav"
    nav.scStateInMsg.subscribeTo(sc.scStateOutMsg)
    sim.AddModelToTask("task", nav, 8)

    guid = hillPoint.hillPoint()
    guid.ModelTag = "hill"
    guid.transNavInMsg.subscribeTo(nav.transOutMsg)
    err = attTrackingError.attTrackingError()
    err.ModelTag = "err"
    # the Hill frame H (x radial out, y along-track, z orbit normal) seen from LVLH:
    # C_HL rows = H axes in L = (-z_L, x_L, -y_L); sigma_R0R is the MRP of H relative to L
    c_hl = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    err.sigma_R0R = list(rbk.C2MRP(c_hl))
    err.attRefInMsg.subscribeTo(guid.attRefOutMsg)
    err.attNavInMsg.subscribeTo(nav.attOutMsg)
    sim.AddModelToTask("task", guid, 7)
    sim.AddModelToTask("task", err, 6)

    ctrl = mrpFeedback.mrpFeedback()
    ctrl.ModelTag = "mrpFeedback"
    ctrl.K = 1.0
    ctrl.P = 3.0
    ctrl.Ki = -1.0  # no integral term
    veh = messaging.VehicleConfigMsgPayload()
    veh.ISCPntB_B = inertia
    veh_msg = messaging.VehicleConfigMsg().write(veh)
    rw_params = rw_factory.getConfigMessage()
    ctrl.guidInMsg.subscribeTo(err.attGuidOutMsg)
    ctrl.vehConfigInMsg.subscribeTo(veh_msg)
    ctrl.rwParamsInMsg.subscribeTo(rw_params)
    ctrl.rwSpeedsInMsg.subscribeTo(rw.rwSpeedOutMsg)
    motor = rwMotorTorque.rwMotorTorque()
    motor.ModelTag = "rwMotorTorque"
    motor.controlAxes_B = [1, 0, 0, 0, 1, 0, 0, 0, 1]
    motor.vehControlInMsg.subscribeTo(ctrl.cmdTorqueOutMsg)
    motor.rwParamsInMsg.subscribeTo(rw_params)
    rw.rwMotorCmdInMsg.subscribeTo(motor.rwMotorTorqueOutMsg)
    sim.AddModelToTask("task", ctrl, 5)
    sim.AddModelToTask("task", motor, 4)

    imu = imuSensor.ImuSensor()
    imu.ModelTag = "imu"
    imu.scStateInMsg.subscribeTo(sc.scStateOutMsg)
    imu.PMatrixGyro = (np.eye(3) * SIGMA_V / np.sqrt(DT_S)).tolist()
    imu.setAMatrixGyro(np.zeros((3, 3)).tolist())  # white rate noise (no Gauss-Markov memory)
    imu.setWalkBoundsGyro([1.0, 1.0, 1.0])
    imu.senRotBias = BIAS0.tolist()
    imu.RNGSeed = cfg["seed"]
    sim.AddModelToTask("task", imu, 3)
    rec = {"imu": imu.sensorOutMsg.recorder(), "sc": sc.scStateOutMsg.recorder()}
    st = None
    if case == "star":
        st = starTracker.StarTracker()
        st.ModelTag = "st"
        st.scStateInMsg.subscribeTo(sc.scStateOutMsg)
        st.PMatrix = (np.eye(3) * np.radians(cfg["sigma_deg"][0])).tolist()
        st.setAMatrix(np.zeros((3, 3)).tolist())
        st.setWalkBounds([1.0, 1.0, 1.0])
        st.RNGSeed = cfg["seed"] + 100
        sim.AddModelToTask("task", st, 3)
        rec["st"] = st.sensorOutMsg.recorder()
    for r in rec.values():
        sim.AddModelToTask("task", r)

    sim.InitializeSimulation()
    duration = orbits * 2 * np.pi / n
    bias_t, bias_v = [0.0], [BIAS0.copy()]
    b = BIAS0.copy()
    t = 0.0
    while t < duration:
        t = min(t + BIAS_STEP_S, duration)
        sim.ConfigureStopTime(macros.sec2nano(t))
        sim.ExecuteSimulation()
        b = b + SIGMA_U * np.sqrt(BIAS_STEP_S) * rng.standard_normal(3)
        imu.senRotBias = b.tolist()
        bias_t.append(t)
        bias_v.append(b.copy())

    t_ns = rec["sc"].times()
    k = np.arange(len(t_ns))
    r = rec["sc"].r_BN_N
    v = rec["sc"].v_BN_N
    sigma = rec["sc"].sigma_BN
    omega = rec["sc"].omega_BN_B
    dr = rec["imu"].DRFramePlatform
    # the bias that produced each increment: the one set before the chunk that holds it
    bias = np.asarray(bias_v)[np.searchsorted(bias_t, (t_ns - 1) * 1e-9, side="right") - 1]
    c_bn = np.array([rbk.MRP2C(s) for s in sigma])
    cols: dict[str, np.ndarray] = {}
    every = (k % SENSOR_EVERY) == 0
    y, mo, d, hh, mm, ss = cfg["epoch"]
    epoch_unix = calendar.timegm((y, mo, d, hh, mm, ss))
    if case == "lvlh":
        cols["t_s"] = t_ns * 1e-9
    else:
        cols["gps_time_ns"] = (epoch_unix - GPS_EPOCH_UNIX_S + GPS_MINUS_UTC_S) * 10**9 + t_ns
    for j, a in enumerate("xyz"):
        cols[f"imu_dtheta_{a}_rad"] = dr[:, j]
    gps_r = r + GPS_SIGMA_M * rng.standard_normal(r.shape)
    gps_v = v + GPS_SIGMA_M_S * rng.standard_normal(v.shape)
    if case == "lvlh":
        e = euler321(c_bn @ np.swapaxes(lvlh_dcm(r, v), -1, -2))
        meas = e + np.radians(cfg["sigma_deg"]) * rng.standard_normal(e.shape)
        for j, a in enumerate(("roll", "pitch", "yaw")):
            cols[f"{a}_deg"] = np.where(every, np.degrees(meas[:, j]), np.nan)
        for j, a in enumerate("xyz"):
            cols[f"gps_r_{a}_m"] = np.where(every, gps_r[:, j], np.nan)
            cols[f"gps_v_{a}_m_s"] = np.where(every, gps_v[:, j], np.nan)
    else:
        q = rec["st"].qInrtl2Case  # scalar first, B relative to N
        for j, a in enumerate("wxyz"):
            cols[f"st_q_{a}"] = np.where(every, q[:, j], np.nan)
        for j, a in enumerate("xyz"):
            cols[f"gps_r_{a}_km"] = np.where(every, gps_r[:, j] / 1e3, np.nan)
            cols[f"gps_v_{a}_km_s"] = np.where(every, gps_v[:, j] / 1e3, np.nan)
    for j, a in enumerate("xyz"):
        cols[f"sigma_BN_{a}"] = sigma[:, j]
    for j, a in enumerate("xyz"):
        cols[f"omega_BN_B_{a}_rad_s"] = omega[:, j]
    for j, a in enumerate("xyz"):
        cols[f"gyro_bias_{a}_deg_h"] = np.degrees(bias[:, j]) * 3600.0
    df = pl.DataFrame(cols)
    # the first row holds no increment (the IMU has no previous sample): leave it out
    return df.slice(1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("recordings/basilisk"))
    ap.add_argument("--case", choices=[*CASES, "both"], default="both")
    ap.add_argument("--orbits", type=float, default=3.1)
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    for case in CASES if a.case == "both" else (a.case,):
        df = simulate(case, a.orbits)
        full = a.out / f"basilisk_{case}.parquet"
        df.write_parquet(full, compression="zstd")
        tcol = df.columns[0]
        t0 = df[tcol][0]
        span = SLICE_S * (1e9 if tcol == "gps_time_ns" else 1.0)
        sl = df.filter(pl.col(tcol) < t0 + span)
        sl.write_parquet(
            HERE / f"basilisk_{case}_slice.parquet",
            compression="zstd",
            compression_level=19,
            statistics=False,
        )
        print(f"{case}: {df.height} rows -> {full}; slice {sl.height} rows")


if __name__ == "__main__":
    main()
