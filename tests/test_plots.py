"""The figures draw in seaborn's themes without importing seaborn (1.8 s with scipy and pandas)."""

import subprocess
import sys

import matplotlib as mpl
import pytest
from matplotlib.colors import colorConverter

from ffrepro import plots


@pytest.mark.parametrize("style", ["white", "whitegrid"])
def test_set_theme_sets_what_seaborns_does(style):
    sns = pytest.importorskip("seaborn")
    with mpl.rc_context():
        sns.set_theme(style=style)
        theirs, their_codes = dict(mpl.rcParams), dict(colorConverter.colors)
        mpl.rcdefaults()
        plots.set_theme(style)
        ours, our_codes = dict(mpl.rcParams), dict(colorConverter.colors)
    sns.set_color_codes("reset")
    differ = {k for k in theirs if theirs[k] != ours[k]}
    assert differ == {"image.cmap"}  # seaborn's own colormap; every drawing names its own
    assert their_codes == our_codes
    assert [tuple(c) for c in sns.color_palette("colorblind")] == [
        mpl.colors.to_rgb(c) for c in plots.COLORBLIND
    ]


def test_drawing_imports_neither_seaborn_nor_scipy_stats_nor_pandas():
    code = (
        "import sys, ffrepro.stages.figures, ffrepro.plots; "
        "print(sorted(m for m in ('seaborn', 'scipy.stats', 'pandas') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
