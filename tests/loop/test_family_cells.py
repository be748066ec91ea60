"""Family cells the controller once lost, run in lock-step as the campaign runs them
(abs_testcell.campaign.run_cell: the member's plant, the scenario, the campaign's
controller config without identified constants), the metrics from the log recorded.

- Which wheel locks are the law's: a lock after the supervisor's passive valves (a
  wheel-speed timeout on the 5 %-dropout sensor: DEGRADED, the pedal's whole pressure
  for a few periods) is the fail-safe reaction's; a lock while the law held the valves
  is the law's.
- The robust law's rebuild after a wet-to-dry jump (controller.rebuild_share), and the
  peak seeker's new start on a new surface that one noisy sample does not fake.
"""

from __future__ import annotations

import pytest

from abs_common.config import deep_merge
from abs_testcell.campaign import load_spec, run_cell


@pytest.fixture(scope="module")
def family():
    spec, _ = load_spec("family")
    return spec


def cell(spec, member: str, scenario: str, seed: int, extra: dict | None = None) -> dict:
    ctl = deep_merge(spec.controller, extra) if extra else spec.controller
    row = run_cell({"member": member, "scenario": scenario, "law": "robust", "seed": seed}, spec.scenarios[scenario], ctl)
    assert row.get("ok"), row.get("error")
    return row


def test_a_lock_after_a_timeouts_passive_valves_is_the_failsafes(family):
    # seed 3 loses three wheel-speed frames in a row at about 15.6 s (3.3 m/s): DEGRADED,
    # valves passive, both wheels lock on mu 0.1 within 20 ms while control resumes
    row = cell(family, "sensor_dropout", "peak010_mu01", 3)
    assert row["degraded_episodes"] >= 1
    assert row["lock_events"] == 2
    assert row["lock_events_failsafe"] == 2
    assert row["lock_events_active"] == 0
    assert row["lock_speed_max_mps"] is None  # no lock of the law's to place
    assert row["fault"] is None


def test_a_lock_under_the_laws_valves_stays_the_laws(family):
    # a 1 N m/ms valve cannot take the dry torque away before the wheel stops on the wet drum
    row = cell(family, "rate_1", "jump_dry_wet", 1)
    assert row["degraded_episodes"] == 0
    assert row["lock_events_active"] >= 1
    assert row["lock_events_failsafe"] == 0
    # it begins at the drop (1.8 s, 0.3 s into the stop from 17.88 m/s; seen 15.27 m/s)
    assert 14.0 < row["lock_speed_max_mps"] < 17.0


def test_the_rebuild_takes_a_heavy_wheel_back_to_its_target_after_a_wet_to_dry_jump(family):
    # heavy wheels (J 1.43 kg m^2): the law alone raised the torque by (x/b3_hat) kv e per
    # period, which the dry tyre's rising side absorbed: 130 ms at slip 0.02-0.08. Measured
    # 0.944 against 0.830 without the rebuild (0.954 with the 0.128 gain before 82d77df; 0.891
    # when the settling was measured against the dithered target: the rear's slip, a little
    # behind the peak seeker's dither, left the band just before the jump and never rebuilt)
    row = cell(family, "wheel_heavy", "jump_wet_dry", 1)
    paper = cell(family, "wheel_heavy", "jump_wet_dry", 1, {"controller": {"rebuild_share": 0.0}})
    assert row["efficiency"] >= 0.93 and paper["efficiency"] < 0.90
    assert row["lock_events"] == 0
    assert row["duty_saturated_max"] < 0.10  # a few periods of full apply, not a relay


def test_one_noisy_sample_is_not_a_new_surface(family):
    # sensor_noisy on the 0.25 peak: a restart on every sample beyond the mean sent the target
    # back to 0.1 again and again (0.953); confirmed by the next samples it climbs (0.981)
    row = cell(family, "sensor_noisy", "peak025_mu03", 1)
    assert row["efficiency"] >= 0.97


RATE_1 = {  # what commissioning finds on rate_1 (a 1 N m/ms valve; abs-testcell campaign's constants)
    "controller": {"b3_hat": 1.3915, "ga_hat_nm_per_ms": 0.9016, "beta_range": [1.0367, 1.2], "actuator": {"lag_ms": 4.0},
                   "measurement_delay": 0.9, "peak_seeking": {"torque_align": 0.68}, "slip_filter": 0.2059,
                   "slip_filter_speed_mps": 17.88},
    "front": {"radius_m": 0.3001}, "rear": {"radius_m": 0.3001},
}


def test_a_duty_thrown_between_its_limits_by_noise_does_not_stop_the_seeker(family):
    # behind a 1 N m/ms valve the speed reading's noise throws the duty between full apply
    # and full release in about a tenth of the cycles; counted as a valve at its limit it
    # held the target at 0.1 on the 0.25 peak (0.899); the valve follows the duty's mean
    row = cell(family, "rate_1", "peak025_mu03", 1, RATE_1)
    assert row["efficiency"] >= 0.97
    assert row["lock_events"] == 0
