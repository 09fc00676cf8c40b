"""The HTML pages' Jinja2 templates and the one environment that renders them.

``base.html`` is the page shell (head, header, footer) with ``style.css`` inlined; ``report.html``
(:mod:`verify.report`) and ``campaign.html`` (:mod:`verify.campaign`) extend it. Autoescaping is
on for every ``.html`` template: the Python side hands over plain data (strings, numbers, bytes
for images) and never writes markup; what the templates print is escaped unless a template marks
it otherwise. Images are inlined as ``data:`` URIs (the :func:`data_uri` filter), so a rendered
page is one self-contained file.

The number filters print plain text: ``g`` (significant figures or an em dash), ``f`` (fixed
decimals), ``qty`` (a number with its unit), ``db`` (a signed change in dB), ``signed``; for binomial
proportions ``prop`` (percent), ``prop_ci`` (rate [interval] (k/n)) and ``seed_ci``.
"""

from __future__ import annotations

import base64
import math
from functools import lru_cache
from typing import Any, Mapping

import jinja2

__all__ = ["render", "environment", "finite", "fmt_g", "fmt_f", "fmt_qty", "fmt_db", "fmt_signed",
           "fmt_prop", "fmt_prop_ci", "fmt_seed_ci", "interval_digits", "data_uri"]


def finite(x) -> bool:
    """True for a finite int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def fmt_g(x, digits: int = 3) -> str:
    """Number with ``digits`` significant figures (no exponent in 1e-3..1e5), or an em dash for None."""
    if not finite(x):
        return "—" if x is None else str(x)
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        text = f"{x:.{digits}g}"
        return f"{x:.0f}" if "e" in text else text
    return f"{x:.{max(digits - 1, 0)}e}"


def fmt_f(x, nd: int = 2) -> str:
    """Number with ``nd`` decimals, or an em dash for None."""
    return f"{x:.{nd}f}" if finite(x) else ("—" if x is None else str(x))


def fmt_qty(x, unit: str, digits: int = 3) -> str:
    """``g(x) unit``, or a bare em dash when ``x`` is missing (not "— s")."""
    return f"{fmt_g(x, digits)} {unit}" if finite(x) else fmt_g(x, digits)


def fmt_db(x) -> str:
    """A change in dB: two decimals, or two significant figures when it is below 0.01 dB (no "-0.00")."""
    return f"{x:+.2f} dB" if abs(x) >= 0.01 or x == 0 else f"{x:+.1e} dB"


def fmt_signed(x) -> str:
    """A dB figure with its sign, two decimals, or an em dash."""
    return (("+" if finite(x) and x > 0 else "") + fmt_f(x, 2)) if x is not None else "—"


def interval_digits(*bounds, nd: int = 2, most: int = 6) -> int:
    """Decimals enough that a bound that is not 1 does not print as 1 (so "contains 1" reads right).

    A failed band's interval excludes 1; at two decimals an upper bound of 0.9996 read "1.00".
    """
    while nd < most and any(finite(b) and b != 1 and round(b, nd) == 1 for b in bounds):
        nd += 1
    return nd


def fmt_prop(x: float) -> str:
    """A proportion in percent: two decimals, or two significant digits below 1 % (a 1e-4 claim stays legible)."""
    return f"{x:.2%}" if x == 0 or x >= 0.01 else f"{100 * x:.2g}%"


def fmt_prop_ci(e: Mapping) -> str:
    """``rate [lo, hi] (k/n)`` of a binomial entry (``rate``, ``ci``, ``k``, ``n``), in percent."""
    return f"{fmt_prop(e['rate'])} [{fmt_prop(e['ci'][0])}, {fmt_prop(e['ci'][1])}] ({e['k']}/{e['n']})"


def fmt_seed_ci(ci) -> str:
    """An interval over seeds in percent, or why there is none."""
    return "needs ≥ 2 seeds" if not all(math.isfinite(x) for x in ci) else f"{ci[0]:.2%} – {ci[1]:.2%}"


def data_uri(data: bytes, mime: str = "image/png") -> str:
    """``data:<mime>;base64,...``: an image inlined into the page."""
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """The pages' Jinja2 environment: templates from this package, autoescaping on for ``.html``."""
    env = jinja2.Environment(loader=jinja2.PackageLoader("verify", "templates"),
                             autoescape=jinja2.select_autoescape(["html"]),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True)
    env.filters.update(g=fmt_g, f=fmt_f, qty=fmt_qty, db=fmt_db, signed=fmt_signed, data_uri=data_uri,
                       prop=fmt_prop, prop_ci=fmt_prop_ci, seed_ci=fmt_seed_ci)
    env.globals.update(finite=finite, interval_digits=interval_digits)
    return env


def render(name: str, **context: Any) -> str:
    """Render the template ``name`` (e.g. ``"report.html"``) with ``context``."""
    return environment().get_template(name).render(**context)
