"""``dvc plots show`` offline: DVC's HTML page with Vega, Vega-Lite and Vega-Embed inlined.

DVC's default page loads the three libraries from a CDN, so it shows nothing without a
network. ``dvc plots show --html-template PAGE`` takes any page with a ``{plot_divs}``
field; :func:`offline_page` is one whose ``<script>`` holds the libraries themselves,
bundled by ``vl-convert-python`` (a dev dependency that ships them). ``make plots`` writes
the page and renders the plots with it:

    python -m tdcr_mdn.dvc_plots .cache/dvc/offline_page.html
    dvc plots show --html-template .cache/dvc/offline_page.html -o reports/dvc_plots

:func:`render_svg` draws one of ``dvc plots show --json``'s specifications offline (the
tests check every plot of dvc.yaml that way).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import vl_convert

from tdcr_mdn.io import atomic_write_text

# the Vega-Lite version of DVC's templates ($schema .../vega-lite/v5.json)
VEGA_LITE = "5.21"

PAGE = """<!DOCTYPE html>
<html>
<head>
    <meta charset="utf-8">
    <title>tdcr-mdn: DVC plots</title>
    <script>{bundle}</script>
    <style>
        body {{ font-family: sans-serif; }}
        table {{ border-spacing: 15px; }}
    </style>
</head>
<body>
    {{plot_divs}}
</body>
</html>
"""


def offline_page() -> str:
    """A page for ``dvc plots show --html-template`` that loads nothing from the network."""
    bundle = vl_convert.javascript_bundle(vl_version=VEGA_LITE)
    # the page is formatted once here, and again by DVC (only its {plot_divs} field)
    return PAGE.format(bundle=bundle.replace("</script", "<\\/script"))


def write_offline_page(path: str | os.PathLike[str]) -> Path:
    """Write :func:`offline_page` to ``path``."""
    atomic_write_text(path, offline_page())
    return Path(path)


def render_svg(spec: dict[str, Any]) -> str:
    """The SVG of one Vega-Lite specification (a ``dvc plots show --json`` content)."""
    return vl_convert.vegalite_to_svg(spec, vl_version=VEGA_LITE)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python -m tdcr_mdn.dvc_plots PAGE.html")
    print(f"offline plots page: {write_offline_page(sys.argv[1])}")
