"""Metadata keys: the filter settings written one key per value and read back exactly, old form too."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.config import FilterConfig, filter_config, load_scenario
from toolkit.errors import InputError
from toolkit.telemetry import metadata as M

#: the toolkit.filter record as the writer before the keyed form wrote it (paper scenario)
LEGACY_PAPER = {
    "t_gyro_s": "0.1",
    "t_update_s": "3.0",
    "sigma_v": "7.27e-06",
    "sigma_u": "5e-10",
    "sigma_e": "1e-06",
    "sigma_n": "0.0011641346110802177,0.0017453292519943296,0.0005811946409141118",
    "initial_sigma_attitude_rad": "0.0017453292519943296",
    "initial_sigma_bias_rad_s": "1.7453292519943296e-06",
    "nis_gate": "16.0",
    "lpf_cutoff_hz": "1.0",
}


def test_every_filter_field_has_keys_with_units() -> None:
    names = {f.name for f in dataclasses.fields(FilterConfig)}
    assert names == set(M.FILTER_KEYS), "add new FilterConfig fields to metadata.FILTER_KEYS"
    units = ("_s", "_hz", "_rad", "_rad_s", "_rad_sqrt_s", "_rad_s_sqrt_s", "_per_sqrt_s")
    dimensionless = {"nis_gate", "initial_sigma_scale_factor"}  # chi-square bound, a ratio
    for keys in M.FILTER_KEYS.values():
        for k in keys:
            assert k.endswith(units) or k in dimensionless, k


def test_keyed_form_round_trips_exactly() -> None:
    fc = filter_config(load_scenario("paper"))
    rec = M.encode_filter(fc)
    assert rec["sigma_n_pitch_rad"] == repr(fc.sigma_n[1]) and "sigma_n" not in rec
    assert all("," not in v for v in rec.values())
    assert M.decode_filter({M.FILTER_NAME: rec}) == fc
    assert M.decode_filter(rec) == fc


def test_legacy_form_still_reads() -> None:
    fc = filter_config(load_scenario("paper"))
    enc = M.encode_filter_legacy(fc)
    assert {k: enc[k] for k in LEGACY_PAPER} == LEGACY_PAPER  # (later fields are added)
    got = M.decode_filter({M.FILTER_NAME: LEGACY_PAPER})
    for f in dataclasses.fields(FilterConfig):  # fields an old file has; the rest default
        if f.name in LEGACY_PAPER:
            assert getattr(got, f.name) == getattr(fc, f.name), f.name
        else:
            assert getattr(got, f.name) == f.default, f.name
    no_lpf = {k: v for k, v in LEGACY_PAPER.items() if k != "lpf_cutoff_hz"}
    assert M.decode_filter(no_lpf).lpf_cutoff_hz == 1.0  # the field's default


def test_legacy_record_of_a_committed_recording() -> None:
    """A recording written before the keyed form (tests/data); its record read with mcap."""
    from mcap.reader import make_reader

    golden = Path(__file__).parent / "data" / "legacy_v1_paper_60s.mcap"
    with open(golden, "rb") as fh:
        recs = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    assert "sigma_n" in recs[M.FILTER_NAME]
    got, ref = M.decode_filter(recs), filter_config(load_scenario("paper"))
    for name in LEGACY_PAPER:
        assert getattr(got, name) == getattr(ref, name), name


pos = st.floats(1e-12, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=50, derandomize=True)
@given(st.tuples(pos, pos, pos, pos, pos, pos, pos, pos, pos, pos))
def test_any_floats_round_trip_bit_for_bit(x) -> None:
    fc = FilterConfig(
        t_gyro_s=x[0],
        t_update_s=x[0] * 3,
        sigma_v=x[1],
        sigma_u=x[2],
        sigma_e=x[3],
        sigma_n=(x[4], x[5], x[6]),
        initial_sigma_attitude_rad=x[7],
        initial_sigma_bias_rad_s=x[8],
        nis_gate=x[9],
    )
    assert M.decode_filter(M.encode_filter(fc)) == fc
    assert M.decode_filter(M.encode_filter_legacy(fc)) == fc


def test_bad_values_name_the_key() -> None:
    rec = M.encode_filter(filter_config(load_scenario("paper")))
    with pytest.raises(InputError, match="'sigma_n_yaw_rad' is missing"):
        M.decode_filter({k: v for k, v in rec.items() if k != "sigma_n_yaw_rad"})
    with pytest.raises(InputError, match="'t_update_s' = 'fast' is not a number"):
        M.decode_filter({**rec, "t_update_s": "fast"})
    with pytest.raises(InputError, match="not finite"):
        M.decode_filter({**rec, "sigma_v_rad_sqrt_s": "nan"})
    assert M.decode_filter({}) is None
