"""One unknown-key check (freqsolver.params.unknown_key / check_keys) for the system, study and sweep files."""

from __future__ import annotations

import pytest

from freqsolver import ModelInputError, load_system
from freqsolver.params import SCHEMA, check_keys, unknown_key
from freqsolver.study import load_studies

_STUDY = 'baseline_speed_kmh = 250.0\n[speed]\ntitle = "speed"\nfigure = 5\n[[speed.case]]\nlabel = "a"\n'


def _raised(fn) -> ModelInputError:
    with pytest.raises(ModelInputError) as exc:
        fn()
    return exc.value


def test_study_file_keys_get_the_same_message_as_any_table(tmp_path):
    f = tmp_path / "study.toml"
    f.write_text(_STUDY.replace("figure = 5", "figure = 5\nfigur = 6"))
    got = _raised(lambda: load_studies(f))
    assert (got.field, str(got)) == ("speed.figur", "speed.figur = 6: unknown key; did you mean 'figure'?; "
                                                    "allowed: case, figure, title")
    same = _raised(lambda: check_keys("speed.", {"figur": 6}, {"title", "figure", "case"}))
    assert str(same) == str(got)
    f.write_text(_STUDY.replace('label = "a"', 'label = "a"\nspeed_km = 100'))
    assert str(_raised(lambda: load_studies(f))) == ("speed.case[0].speed_km = 100: unknown key; did you mean "
                                                     "'speed_kmh'?; allowed: label, set, speed_kmh")


def test_system_keys_from_set_file_and_study_case_share_the_message(tmp_path):
    allowed = ", ".join(sorted(SCHEMA))
    by_set = _raised(lambda: load_system(overrides={"track.fastener.kk": 1.0}))
    assert str(by_set) == ("track.fastener.kk = 1.0: unknown parameter; did you mean 'track.fastener.k' or "
                           f"'track.fastener.c' or 'track.sleeper.m'?; allowed: {allowed}")
    f = tmp_path / "sys.toml"
    f.write_text(load_system().to_toml().replace("[track.fastener]\n", "[track.fastener]\nkk = 1.0\n"))
    assert str(_raised(lambda: load_system(f))) == str(by_set)  # a key in a file: the same words
    s = tmp_path / "study.toml"
    s.write_text(_STUDY + 'set = { "track.fastener.kk" = 1.0 }\n')
    in_case = _raised(lambda: load_studies(s))
    assert str(in_case) == str(unknown_key("speed.case[0].set.track.fastener.kk", 1.0, "track.fastener.kk", SCHEMA,
                                           "parameter", hint='write dotted keys quoted: "track.fastener.k" = 4e7'))
