"""The validity map of the contact models: where each prediction of a Hertz-contact campaign holds.

A campaign with ``contacts = ["hertz"]`` and ``irregularity_scales`` (``data/campaigns/validity.toml``)
runs the Hertz twin over speed x irregularity level x seed. Each task's result carries its contact
summary (:func:`verify.campaign.task_contact`); this module turns them into the map: per speed and
level, whether the linear spectra pass, whether the equivalent-linearised spectra pass, whether each
model's prediction of the time in separation (and of the other judged figures) lies inside the
measured interval on every wheel, and the ratio of the measured largest force to the linear model's
expected largest force. The first level at which each prediction fails, per speed, is stated.
"""

from __future__ import annotations

import math

__all__ = ["validity_rows", "validity_map", "first_failures", "validity_html", "validity_context", "ROW_KEYS", "SPECTRA_GROUPS"]

#: Columns of a map row (one per task).
ROW_KEYS = ("case", "speed_kmh", "seed", "scale", "dq_q_rms", "linear_spectra", "equivalent_spectra", "k_ratio",
            "spectra_vehicle", "spectra_contact_force", "spectra_rail", "spectra_track", "spectra_compression",
            "equivalent_differs",
            "separation_measured", "separation_lo", "separation_hi", "separation_linear", "separation_equivalent",
            "separation_linear_ok", "separation_equivalent_ok", "figures_linear_ok", "figures_equivalent_ok",
            "largest_f_over_p0", "largest_linear_expected", "largest_ratio_to_linear", "largest_impact_estimate",
            "n_separations")


#: Channel groups of the map's spectra columns (freqsolver.channels.group -> column).
SPECTRA_GROUPS = {"spectra_vehicle": ("carbody", "bogie1", "bogie2", "wheelset"), "spectra_contact_force": ("contact",),
                  "spectra_rail": ("rail",), "spectra_track": ("sleeper", "ballast"),
                  "spectra_compression": ("compression",)}


def _groups_passed(channels: dict) -> dict:
    """Per map column, whether every channel of its groups passes (None: no such channel)."""
    from freqsolver.channels import group

    out = {}
    for col, groups in SPECTRA_GROUPS.items():
        vs = [c["passed"] for n, c in channels.items() if group(n) in groups]
        out[col] = all(vs) if vs else None
    return out


def _all_inside(wheels: dict, model: str, figure: str | None = None) -> bool | None:
    vs = [r.get(f"{model}_verdict") for w in wheels.values() for r in w["figures"]
          if figure is None or r["figure"] == figure]
    vs = [v for v in vs if v is not None]
    return all(v == "inside" for v in vs) if vs else None


def validity_rows(results: list[dict]) -> list[dict]:
    """One row per Hertz task: the figures of the map.

    Parameters
    ----------
    results : list of dict
        Campaign task results (``verify.campaign.run_task``); tasks without a Hertz contact
        summary are skipped.

    Returns
    -------
    list of dict
        Keys :data:`ROW_KEYS`. Per-wheel figures are reduced to the worst wheel: the largest
        measured separation fraction and force ratio, and a prediction counts as holding only if
        it lies inside the interval on every wheel.
    """
    rows = []
    for r in results:
        con = r.get("contact")
        if not con or con.get("law") != "hertz":
            continue
        wheels = con["safety"]["wheels"]
        sep = {j: next(f for f in w["figures"] if f["figure"] == "time in separation") for j, w in wheels.items()}
        jmax = max(sep, key=lambda j: sep[j]["measured"])
        big = {j: w["largest"] for j, w in wheels.items()}
        jbig = max(big, key=lambda j: big[j]["measured_f_over_p0"])
        eq = con.get("equivalent") or {}
        eq_ch = eq.get("channels") or {}
        differs = sum(1 for n, c in eq_ch.items() if n in r["channels"] and c["passed"] != r["channels"][n]["passed"])
        rows.append({**_groups_passed(r["channels"]), "equivalent_differs": differs,
            "case": r["case"], "speed_kmh": r["config"]["speed_kmh"], "seed": r["config"]["seed"],
            "scale": r.get("irregularity_scale", 1.0),
            "dq_q_rms": max(w["dq_q_rms"] for w in wheels.values()),
            "linear_spectra": bool(r["passed"]), "equivalent_spectra": eq.get("passed"),
            "k_ratio": min(eq.get("k_ratio") or [math.nan]),
            "separation_measured": sep[jmax]["measured"], "separation_lo": sep[jmax]["lo"],
            "separation_hi": sep[jmax]["hi"], "separation_linear": sep[jmax].get("linear"),
            "separation_equivalent": sep[jmax].get("equivalent"),
            "separation_linear_ok": _all_inside(wheels, "linear", "time in separation"),
            "separation_equivalent_ok": _all_inside(wheels, "equivalent", "time in separation"),
            "figures_linear_ok": _all_inside(wheels, "linear"),
            "figures_equivalent_ok": _all_inside(wheels, "equivalent"),
            "largest_f_over_p0": big[jbig]["measured_f_over_p0"],
            "largest_linear_expected": big[jbig]["linear_expected_f_over_p0"],
            "largest_ratio_to_linear": big[jbig]["ratio_to_linear"],
            "largest_impact_estimate": big[jbig]["linear_impact_f_over_p0"],
            "n_separations": sum(w["n_separations"] for w in wheels.values()),
        })
    return sorted(rows, key=lambda x: (x["speed_kmh"], x["scale"], x["seed"], x["case"]))


def validity_map(rows: list[dict]) -> dict:
    """Rows grouped by (speed, level): the fraction of seeds where each prediction holds.

    Parameters
    ----------
    rows : list of dict
        From :func:`validity_rows`.

    Returns
    -------
    dict
        ``speeds``, ``scales`` and ``cells[(speed, scale)]`` with ``n`` (seeds), the fraction holding
        of ``linear_spectra``, ``equivalent_spectra``, ``separation_linear_ok``,
        ``separation_equivalent_ok``, ``figures_linear_ok``, ``figures_equivalent_ok``, and the means of
        ``dq_q_rms``, ``separation_measured``, ``largest_ratio_to_linear``, ``k_ratio``.
    """
    keys_frac = ("linear_spectra", "equivalent_spectra", "separation_linear_ok", "separation_equivalent_ok",
                 "figures_linear_ok", "figures_equivalent_ok", *SPECTRA_GROUPS)
    keys_mean = ("dq_q_rms", "separation_measured", "largest_ratio_to_linear", "largest_f_over_p0", "k_ratio",
                 "equivalent_differs")
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["speed_kmh"], r["scale"]), []).append(r)
    out = {}
    for key, rs in cells.items():
        c = {"n": len(rs)}
        for k in keys_frac:
            vals = [bool(x[k]) for x in rs if x[k] is not None]
            c[k] = sum(vals) / len(vals) if vals else None
        for k in keys_mean:
            vals = [float(x[k]) for x in rs if x[k] is not None and math.isfinite(float(x[k]))]
            c[k] = sum(vals) / len(vals) if vals else None
        out[key] = c
    return {"speeds": sorted({k[0] for k in out}), "scales": sorted({k[1] for k in out}), "cells": out}


def first_failures(vmap: dict) -> dict:
    """Per speed and prediction, the lowest level at which it fails in at least half the seeds.

    Parameters
    ----------
    vmap : dict
        From :func:`validity_map`.

    Returns
    -------
    dict
        ``{prediction: {speed: (scale, dq_q_rms) or None}}`` (None: holds at every level run).
    """
    preds = ("linear_spectra", "equivalent_spectra", "separation_linear_ok", "separation_equivalent_ok",
             "figures_linear_ok", "figures_equivalent_ok", *SPECTRA_GROUPS)
    out: dict = {p: {} for p in preds}
    for p in preds:
        for v in vmap["speeds"]:
            out[p][v] = None
            for a in vmap["scales"]:
                c = vmap["cells"].get((v, a))
                if c and c[p] is not None and c[p] < 0.5:
                    out[p][v] = (a, c["dq_q_rms"])
                    break
    return out


_LABELS = {"linear_spectra": "linear spectra pass (every channel)",
           "spectra_vehicle": "car body, bogies, wheelsets", "spectra_contact_force": "contact forces",
           "spectra_rail": "rail", "spectra_track": "sleepers, ballast", "spectra_compression": "contact compression",
           "equivalent_spectra": "equivalent spectra pass (every channel)",
           "separation_linear_ok": "separation: linear prediction inside",
           "separation_equivalent_ok": "separation: equivalent prediction inside",
           "figures_linear_ok": "all safety figures: linear inside",
           "figures_equivalent_ok": "all safety figures: equivalent inside"}


def validity_context(vmap: dict) -> dict | None:
    """The map as plain data for the ``validity.html`` template (None for an empty map).

    Parameters
    ----------
    vmap : dict
        From :func:`validity_map`.

    Returns
    -------
    dict or None
        ``labels`` (column headers of the predictions), ``speeds`` (per speed ``{"v": "250", "rows": [...]}``, a
        row ``{"level", "dq_q", "cells": [(css class, text)], "tail": [text]}``) and ``first_failures``
        (``[(label, text)]``); every number already formatted.
    """
    if not vmap["cells"]:
        return None

    def frac(x):
        if x is None:
            return ("na", "-")
        return ("ok" if x >= 0.999 else "bad" if x < 0.5 else "mixed", f"{x:.0%}")

    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    speeds = []
    for v in vmap["speeds"]:
        rows = []
        for a in vmap["scales"]:
            c = vmap["cells"].get((v, a))
            if not c:
                continue
            rows.append({"level": f"x{a:g}", "dq_q": num(c["dq_q_rms"], ".3f"),
                         "cells": [frac(c[k]) for k in _LABELS],
                         "tail": [num(c["separation_measured"], ".2e"), num(c["largest_ratio_to_linear"], ".2f"),
                                  num(c["k_ratio"], ".4f"), num(c["equivalent_differs"], ".1f"), str(c["n"])]})
        speeds.append({"v": f"{v:g}", "rows": rows})
    ff = [(_LABELS[p], "; ".join(f"{v:g} km/h " + ("holds at every level" if x is None
                                                   else f"x{x[0]:g} (dQ/Q RMS {x[1]:.2f})")
                                 for v, x in by_speed.items()))
          for p, by_speed in first_failures(vmap).items()]
    return {"labels": list(_LABELS.values()), "speeds": speeds, "first_failures": ff}


def validity_html(vmap: dict) -> str:
    """The map as an HTML section (``verify/templates/validity.html``, the one ``campaign.html`` includes).

    Parameters
    ----------
    vmap : dict
        From :func:`validity_map`.
    """
    ctx = validity_context(vmap)
    if ctx is None:
        return ""
    from . import templates

    return templates.render("validity.html", validity=ctx)
