"""Joint-log identification on logs that do not look like ours: starting or ending under load, other
sampling rates and column layouts, holds and quiet stretches between loads; and the noise-aware estimate."""

import math

import numpy as np
import pytest

import stiffopt
from stiffopt.identify.joint_logs import LoadLog, identify, loading_compliance, read_log
from stiffopt.identify.noise import difference_sigma, rest_level, simex_loading_compliance
from stiffopt.identify.synthetic_log import synthetic_log


@pytest.fixture(scope="module")
def iiwa14():
    return stiffopt.load_robot("iiwa14")


def _crop(s, t_from=None, t_to=None):
    m = np.ones(s.time.size, dtype=bool)
    if t_from is not None:
        m &= s.time >= t_from
    if t_to is not None:
        m &= s.time <= t_to
    return LoadLog.from_arrays(s.time[m], s.q_cmd[m], s.q_msr[m], s.tau_ext[m], source="cropped")


@pytest.mark.parametrize("seed", [0, 3])
def test_log_starting_mid_load_identified_as_well_as_at_rest(seed, iiwa14):
    """The issue's failure: a log that begins with the first push ('never loaded, max |tau| 195 N m')."""
    s = synthetic_log(seed=seed)
    full = identify(s.to_load_log(), iiwa14)
    p = s.pulses[0]
    cut = identify(_crop(s, t_from=p.start + 0.6 * p.rise), iiwa14)
    assert cut.missing == []
    rel_full = full.compliance / s.true_compliance - 1
    rel_cut = cut.compliance / s.true_compliance - 1
    assert np.all(np.abs(rel_cut) < 0.05) and np.all(np.abs(rel_full) < 0.05)
    assert np.max(np.abs(rel_cut)) <= np.max(np.abs(rel_full)) + 0.01
    for jf, jc in zip(full.joints, cut.joints):
        assert jc.starts_loaded and not jf.starts_loaded
        assert jc.flags == () and jc.cycles == jf.cycles  # the cut load still counts (its rise is kept)
        assert jc.torque_offset == pytest.approx(jf.torque_offset, abs=0.005 * jf.torque_limit)
        np.testing.assert_allclose(jc.torque_offset, s.torque_offset[jc.index], atol=0.005 * jc.torque_limit)


def test_log_starting_at_the_peak_and_ending_under_load(iiwa14):
    s = synthetic_log(seed=4)
    p0, pl = s.pulses[0], s.pulses[-1]
    res = identify(_crop(s, t_from=p0.start + p0.rise, t_to=pl.start + 0.7 * pl.rise), iiwa14)
    assert res.missing == []
    assert all(j.starts_loaded and j.ends_loaded for j in res.joints)
    np.testing.assert_allclose(res.compliance, s.true_compliance, rtol=0.05)


def test_joint_truly_never_loaded_still_reported(iiwa14):
    s = synthetic_log(seed=5, n_pulses=6)
    p = s.pulses[0]
    log = _crop(s, t_from=p.start + 0.5 * p.rise)
    tau = log.tau_ext.copy()
    tau[:, 4] = -7.0 + np.random.default_rng(1).normal(0, 0.3, tau.shape[0])  # gravity + noise only
    res = identify(LoadLog.from_arrays(log.time, log.q_cmd, log.q_msr, tau), iiwa14)
    assert res.missing == ["iiwa_joint_5"]
    j = res.joints[4]
    assert "not_loaded" in j.flags and math.isnan(j.compliance) and not j.starts_loaded
    assert j.torque_offset == pytest.approx(-7.0, abs=0.05)
    with pytest.raises(stiffopt.errors.InputError, match="iiwa_joint_5.*never loaded"):
        res.compliance_map()


def test_no_rest_anywhere_is_not_a_number(iiwa14):
    t = np.arange(0, 20, 0.01)
    tau = 50 * np.sin(2 * np.pi * 0.3 * t)[:, None] * np.ones((1, 7))  # always moving: never at rest
    q = np.zeros_like(tau)
    res = identify(LoadLog.from_arrays(t, q, q + 1e-4 * tau, tau), iiwa14)
    assert all("not_at_rest" in j.flags and not j.identified for j in res.joints)
    with pytest.raises(stiffopt.errors.InputError, match="no rest stretch for the torque offset"):
        res.compliance_map()


def _foreign_log(rate=125.0, seed=0, c=(1.5e-4, 3e-4), limit=(150.0, 60.0), noise=0.002, jitter=0.2):
    """A log from a different 'robot': static spring behind a first-order lag (10 ms), trapezoid loads
    with holds and triangles, rests of 2-6 s, starting and ending under load, jittered sampling."""
    rng = np.random.default_rng(seed)
    n = len(c)
    c = np.asarray(c)
    lim = np.asarray(limit)
    segs, t0 = [], -0.4  # the first load started 0.4 s before the log
    while t0 < 60:
        rise, hold, fall = rng.uniform(0.4, 1.0), rng.choice([0.0, rng.uniform(0.2, 0.8)]), rng.uniform(0.1, 0.3)
        peak = rng.uniform(0.25, 0.6, n) * lim * rng.choice([-1, 1], n)
        segs.append((t0, rise, hold, fall, peak))
        t0 += rise + hold + fall + rng.uniform(2.0, 6.0)
    t_end = segs[-1][0] + 0.5 * segs[-1][1]  # ends in the middle of the last rise
    dt = 1.0 / rate
    t = np.cumsum(np.r_[0.0, dt * (1 + jitter * rng.uniform(-0.5, 0.5, int(t_end / dt)))])
    tau = np.zeros((t.size, n))
    rises = []
    for (a, rise, hold, fall, peak) in segs:
        u = np.clip((t - a) / rise, 0, 1)
        d = np.clip((t - a - rise - hold) / fall, 0, 1)
        shape = np.where(t < a + rise, u, 1 - d) * (t >= a) * (t <= a + rise + hold + fall)
        tau += shape[:, None] * peak
        rises.append((a, a + rise, peak))
    e = np.zeros_like(tau)  # first-order lag, time constant 10 ms
    for k in range(1, t.size):
        h = t[k] - t[k - 1]
        e[k] = e[k - 1] + (c * tau[k] - e[k - 1]) * (1 - math.exp(-h / 0.01))
    e[0] = c * tau[0]
    truth = []
    for j in range(n):
        idx = np.concatenate([np.flatnonzero((t >= a) & (t <= b) & (np.abs(tau[:, j]) >= 0.2 * abs(p[j])))
                              for a, b, p in rises])
        truth.append(loading_compliance(e[idx, j], tau[idx, j], 0.9))
    offset = rng.uniform(-0.2, 0.2, n) * lim
    tau_log = tau + offset + rng.normal(0, noise, tau.shape) * lim
    q_cmd = np.tile(rng.uniform(-1, 1, n), (t.size, 1))
    q_msr = q_cmd + e + rng.normal(0, 1e-6, e.shape)
    return t, q_cmd, q_msr, tau_log, np.array(truth), offset


@pytest.mark.parametrize("rate", [125.0, 1000.0, 40.0])
def test_foreign_log_other_layout_rate_and_loads(tmp_path, rate):
    t, qc, qm, tau, truth, offset = _foreign_log(rate=rate)
    n = truth.size
    # columns grouped by kind, torques first, extra columns, a comment line, semicolon-free CSV
    cols = [f"tau_ext_{j + 1}" for j in range(n)] + ["status"] + [f"q_msr_{j + 1}" for j in range(n)]
    cols += ["time"] + [f"q_cmd_{j + 1}" for j in range(n)] + [f"qd_{j + 1}" for j in range(n)]
    data = np.column_stack([tau, np.zeros(t.size), qm, t, qc, np.zeros((t.size, n))])
    p = tmp_path / "foreign.csv"
    with open(p, "w") as fh:
        fh.write("# exported by another controller\n" + ",".join(cols) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.12g")
    log = read_log(p)
    res = identify(log, torque_limit=[150.0, 60.0])
    assert res.missing == []
    np.testing.assert_allclose(res.compliance, truth, rtol=0.03)
    assert np.all(np.abs([j.torque_offset - o for j, o in zip(res.joints, offset)]) < 0.005 * np.array([150.0, 60.0]))
    for j in res.joints:
        assert j.starts_loaded and j.ends_loaded and j.rest_stretches >= 8
        assert "not_at_rest" not in j.flags


def test_rest_level_prefers_the_longest_quiet_level():
    rng = np.random.default_rng(0)
    t = np.arange(0, 30, 0.01)
    tau = np.full(t.size, 12.0)
    tau[(t > 5) & (t < 7)] = 80.0  # a 2 s hold under load (quiet, but not the rest)
    tau[t < 1] = 60.0  # starts loaded
    tau += rng.normal(0, 0.2, t.size)
    rl = rest_level(t, tau)
    assert rl.offset == pytest.approx(12.0, abs=0.02)
    assert not np.any(rl.rest[(t > 5.3) & (t < 6.7)]) and not np.any(rl.rest[t < 0.8])
    assert rl.sigma == pytest.approx(0.2, rel=0.1) and rl.stretches == 2
    assert difference_sigma(tau, rl.rest) == pytest.approx(0.2, rel=0.1)


# ---------------------------------------------------------------------------------- noise-aware estimate
def test_simex_removes_the_noise_bias_of_a_quantile():
    """Ratios e/tau uniform in [1, 2] (x1e-4): the 90 % line is 1.9e-4. Noise on both spreads the
    ratios and lifts the naive quantile; SIMEX with the true noise levels brings it back."""
    rng = np.random.default_rng(1)
    k = 4000
    tau = rng.uniform(20, 100, k) * rng.choice([-1, 1], k)
    e = rng.uniform(1, 2, k) * 1e-4 * tau
    se, st = 1.5e-3, 3.0
    en, tn = e + rng.normal(0, se, k), tau + rng.normal(0, st, k)
    sx = simex_loading_compliance(en, tn, se, st, 0.9)
    true = np.quantile(e / tau, 0.9)
    assert sx.naive > true * 1.03
    assert abs(sx.corrected / true - 1) < 0.3 * abs(sx.naive / true - 1)
    assert sx.bias == pytest.approx(sx.naive - sx.corrected)
    assert np.all(np.diff(sx.curve) > 0)  # more noise, higher line
    assert simex_loading_compliance(e, tau, 0.0, 0.0).corrected == pytest.approx(true)


@pytest.mark.parametrize("mult", [1, 5])
def test_noise_corrected_estimate_closer_than_thesis(mult, iiwa14):
    """Table of docs/identify.md: at the generator's noise (x1) and five times that (x5) the corrected
    estimate is closer to the truth on average; the thesis' line is biased upward, increasingly with noise."""
    err_t, err_c, bias = [], [], []
    for seed in (0, 1):
        s = synthetic_log(seed=seed, torque_noise=0.003 * mult, position_noise=2e-6 * mult)
        res = identify(s.to_load_log(), iiwa14)
        err_t.append(res.compliance / s.true_compliance - 1)
        err_c.append(res.compliance_noise_corrected / s.true_compliance - 1)
        bias.append(np.array([j.noise_bias for j in res.joints]) / s.true_compliance)
        rows = res.table()
        assert all(r["compliance_noise_corrected"] and r["noise_bias"] is not None for r in rows)
        # the noise levels measured on the rest stretches are the generator's
        np.testing.assert_allclose([j.sigma_torque for j in res.joints], 0.003 * mult * iiwa14.effort_limit,
                                   rtol=0.1)
    err_t, err_c, bias = map(np.array, (err_t, err_c, bias))
    assert np.mean(np.abs(err_c)) < np.mean(np.abs(err_t))
    assert np.mean(err_t) > 0  # biased upward
    if mult == 5:
        assert np.mean(err_t) > 0.025 and np.max(np.abs(err_c)) < 0.025
        np.testing.assert_allclose(bias.mean(), err_t.mean() - err_c.mean(), rtol=1e-9)
        assert abs(bias.mean() - err_t.mean()) < 0.01  # the estimated bias is the actual one within 1 %


def test_generator_can_start_and_end_under_load(iiwa14):
    s = synthetic_log(seed=6, starts_loaded=True, ends_loaded=True)
    assert s.time[0] == 0.0 and np.all(np.abs(s.tau_true[0]) > 0.05 * iiwa14.effort_limit)
    assert np.all(np.abs(s.tau_true[-1]) > 0.05 * iiwa14.effort_limit)
    res = identify(s.to_load_log(), iiwa14)
    assert all(j.starts_loaded and j.ends_loaded and j.flags == () for j in res.joints)
    np.testing.assert_allclose(res.compliance, s.true_compliance, rtol=0.05)
