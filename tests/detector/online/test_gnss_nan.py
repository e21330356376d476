"""NaN GNSS values (no fix) are missing data all the way down: scaler, Teachers,
Student, the online runtime. One rule (models/preprocess.py): hold the channel's last
valid value, before any the nominal training mean; ``gnss.fix`` carries the validity.
"""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.detector.online.detector import OnlineDetector
from faultbed.models.preprocess import ChannelScaler
from faultbed.models.student import Student, StudentConfig
from faultbed.models.teacher import make_teacher
from faultbed.scenarios import MissionSpec, make_fault, simulate

CHANNELS = (
    "gnss.fix",
    "gnss.sats",
    "gnss.hdop",
    "gnss.cn0",
    "gnss.east",
    "gnss.speed",
    "wheel.fl.speed",
    "battery.current",
)
SPEC = MissionSpec(duration_s=40.0, pedestrian_rate_per_min=0.0)
L = 16


def _x(rec):
    return np.stack([rec.channel(c) for c in CHANNELS], axis=1)


@pytest.fixture(scope="module")
def data():
    nominal = _x(simulate(SPEC, 5))
    jams = [
        make_fault(
            "gnss_jamming",
            name=f"jam-{i}",
            start=s,
            duration=d,
            parameters={"suppression_db": 45.0},
        )
        for i, (s, d) in enumerate([(0.0, 4.0), (20.0, 10.0)])
    ]
    faulty = simulate(SPEC, 6, jams)
    return nominal, _x(faulty), faulty.channel("gnss.fix")


def test_no_fix_means_nan_hdop_and_the_scaler_holds_it(data):
    nominal, x, fix = data
    h = CHANNELS.index("gnss.hdop")
    nofix = fix == 0
    assert nofix[:50].all() and nofix[1200:1400].all() and not nofix[300:900].any()
    assert np.array_equal(np.isnan(x[:, h]), nofix)
    scaler = ChannelScaler().fit([nominal])
    z = scaler.transform(x)
    assert np.isfinite(z).all()
    # Leading gap: the training mean (0 after scaling); later gap: the last valid value.
    assert (z[:50, h] == 0.0).all()
    last_valid = np.flatnonzero(~nofix[:1200])[-1]
    assert (z[1200:1400, h] == z[last_valid, h]).all()
    # What the old sentinel did: 99 read as a value is hundreds of standard deviations.
    sentinel = np.where(nofix, 99.0, x[:, h])
    assert np.abs((sentinel - scaler.mean[h]) / scaler.scale[h]).max() > 100
    # Filled gaps add no value beyond the valid readings.
    assert np.abs(z[:, h]).max() == np.abs(z[~nofix, h]).max()


def test_teacher_student_and_online_runtime_score_finite_through_the_gaps(data):
    nominal, x, _ = data
    teacher = make_teacher("pca", CHANNELS, window=8).fit([nominal], seed=0)
    s = teacher.score(x)
    assert s.shape == (x.shape[0],) and np.isfinite(s).all()

    target = teacher.score(nominal)
    cfg = StudentConfig(window=L, n_kernels=84, stride=2, fit_windows=64, channels=CHANNELS)
    student = Student.fit([nominal], [target], [np.ones(len(target))], cfg, seed=0)
    batch = student.score(x)
    assert np.isfinite(batch[L - 1 :]).all()

    det = OnlineDetector(student)
    online = np.array([det.step(row).score for row in x])
    assert np.isfinite(online[L - 1 :]).all()
    np.testing.assert_allclose(online[L - 1 :], batch[L - 1 :], rtol=1e-5, atol=1e-6)
