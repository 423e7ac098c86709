"""``python -m src.analysis.offline_plots``: ``dvc plots show`` pages that open offline.

DVC's plots page loads Vega, Vega-Lite and Vega-Embed from a CDN, so it is blank on a machine
without internet. This writes an HTML template for it with the three libraries inline
(``.dvc/plots/offline.html``, bundled by vl-convert, the Vega project's own packager; the
``plots`` extra) and points this checkout's DVC at it (``plots.html_template`` in
``.dvc/config.local``, which git ignores): every later ``dvc plots show`` or ``dvc plots diff``
writes a self-contained page. The template is made, not committed: it is 0.9 MB of
generated JavaScript.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from src.files import atomic_write

#: The Vega-Lite version DVC's templates are written for.
VEGA_LITE = "5.21"
#: The template's name inside ``.dvc/``.
TEMPLATE = Path("plots") / "offline.html"

_PAGE = """<!DOCTYPE html>
<html>
<head>
    {refresh_tag}
    <meta charset="utf-8">
    <title>DVC Plot</title>
    <script>%s</script>
    <style>
        table {
            border-spacing: 15px;
        }
    </style>
</head>
<body>
    {plot_divs}
</body>
</html>
"""


def offline_template() -> str:
    """DVC's page with the Vega libraries inline in place of its ``{scripts}`` (the CDN's
    script tags, which DVC inserts only where a template asks for them)."""
    import vl_convert

    bundle = vl_convert.javascript_bundle(vl_version=VEGA_LITE).replace("</script", "<\\/script")
    return _PAGE % bundle


def install(repo: Path) -> Path:
    """Write the template into ``repo``'s ``.dvc/`` and set it as the checkout's own
    ``plots.html_template``; the template's path."""
    dvc_dir = repo / ".dvc"
    if not dvc_dir.is_dir():
        raise SystemExit(f"invalid settings: {repo} is not a DVC repository (no .dvc/)")
    path = dvc_dir / TEMPLATE
    path.parent.mkdir(parents=True, exist_ok=True)
    page = offline_template().encode()
    atomic_write(path, lambda f: f.write(page))
    subprocess.run(
        [sys.executable, "-m", "dvc", "config", "--local", "plots.html_template", str(TEMPLATE)],
        cwd=repo,
        check=True,
    )
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m src.analysis.offline_plots", description=__doc__
    )
    parser.add_argument("--repo", type=Path, default=Path.cwd(), help="the DVC repository")
    args = parser.parse_args(argv)
    path = install(args.repo)
    print(f"dvc plots show now writes pages that open offline (template {path})")


if __name__ == "__main__":
    main()
