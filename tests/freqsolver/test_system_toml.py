"""System.from_toml: the inverse of System.to_toml (a log's system_toml read back)."""

from __future__ import annotations

import pytest

from freqsolver import ModelInputError, load_system
from freqsolver.cliopts import parse_sets
from freqsolver.params import System


@pytest.mark.parametrize("sets", [
    [],
    ["track.fastener.k=1.2e8", "vehicle.primary.c=6e4", "layout.wheel1_offset=0.1"],
    ["irregularity.A_v=1.08e-6", "contact.kh=1.1e9", "track.fe_elements_per_bay=3"],
])
def test_round_trip_is_exact(sets):
    s = load_system(overrides=parse_sets(sets))
    back = System.from_toml(s.to_toml(), source=s.source)
    assert back == s  # every parameter group, field by field (floats written with repr: exact)
    assert back.to_toml() == s.to_toml() and back.tree == s.tree
    assert back.kh == s.kh and back.static_wheel_load == s.static_wheel_load


def test_round_trip_of_a_tabulated_spectrum(tmp_path):
    csv = tmp_path / "spec.csv"
    csv.write_text("# spatial PSD\nOmega_rad_per_m,S_m2_per_rad_per_m\n0.01,1e-3\n1.0,1e-7\n10.0,1e-10\n")
    s = load_system(overrides={"irregularity.kind": "table", "irregularity.file": str(csv)})
    back = System.from_toml(s.to_toml())
    assert back.irregularity == s.irregularity and back.irregularity.file == str(csv)
    assert back.source == "<toml>"


@pytest.mark.parametrize("text, field", [
    ("[vehicle\nshare = 0.5", "system_toml"),                   # not TOML
    (None, "system_toml"),                                      # no text at all
    ("[vehicle]\nshare = 0.5\n", "contact.G"),                  # TOML, but not a whole system (first missing key)
])
def test_bad_text_names_the_field(text, field):
    with pytest.raises(ModelInputError) as exc:
        System.from_toml(text, source="run.mcap (metadata)")
    assert exc.value.field == field
