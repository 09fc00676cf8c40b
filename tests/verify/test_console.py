"""The console summary of verify run/compare: counts first, then only what needs a look (issue 18 item 7)."""

from verify.pipeline import summary_text
from verify.summary import Summary


def _chan(n_failed, passed, rms):
    return {"pass_rate": 1 - n_failed / 20, "n_bands": 20, "n_failed": n_failed, "allowed_failures": 1,
            "rms_est": rms, "rms_ana": 1.0, "rms_ratio": rms, "rms_ratio_ci": [rms * 0.95, rms * 1.05],
            "lsd_db": 0.5, "passed": passed, "bands": []}


SUMMARY = {"format": "railvib-verify/1", "versions": {}, "system_toml": "", "speed_kmh": 250.0, "seed": 1,
           "synthesis": "random_phase", "timings_s": {}, "modes": {"fixed": {
               "duration_s": 60.0, "passed": False, "confidence": 0.99, "f_range_hz": [1.0, 80.0],
               "method": "random_phase", "channel_false_alarm": 1e-4,
               "channels": {"carbody.bounce.acc": _chan(0, True, 1.01), "rail1.acc": _chan(5, False, 0.97),
                            "contact1.force": _chan(1, True, 1.00), "bogie1.bounce.acc": _chan(0, True, 1.15)}}},
           "moving_vs_fixed": {"contact1.force": {"statement": "a long sentence", "max_departure_db": -2.84,
                                                  "at_hz": 39.8}},
           "paper": None, "exit": {"fixed_passed": False}}


def test_compact_summary_counts_and_shows_only_what_needs_a_look():
    text = summary_text(SUMMARY, verbose=False)
    first = text.splitlines()[0]
    # 3 of 4 channels pass; 80 bands less the 6 failed
    assert first.startswith("fixed mode: FAIL: 3 of 4 channels pass, 74 of 80 bands inside their 99% intervals")
    assert "rail1.acc" in text and "FAIL" in text.splitlines()[2]
    assert "contact1.force" in text and "marginal" in text  # passed with a failed band the rule allows
    assert "bogie1.bounce.acc" in text  # RMS ratio 1.15 outside 0.9-1.1
    assert "carbody.bounce.acc" not in text  # all bands and RMS fine: not printed
    assert "contact1.force -2.8 dB at 39.8 Hz" in text and "a long sentence" not in text


def test_verbose_summary_has_every_row_and_the_statements():
    text = summary_text(SUMMARY, verbose=True)
    assert all(c in text for c in SUMMARY["modes"]["fixed"]["channels"]) and "a long sentence" in text


def test_typed_summary_and_its_dict_print_the_same():
    typed = Summary.from_dict(SUMMARY)
    for verbose in (False, True):
        assert summary_text(typed, verbose=verbose) == summary_text(SUMMARY, verbose=verbose)
