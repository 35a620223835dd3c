"""Design charts drawn from synthetic point statistics whose frequencies are known."""
import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from designkit.acquisition import point_statistics  # noqa: E402
from designkit.plots import MECHANISM_COLOURS, replicate_state_diagram  # noqa: E402


def table(points):
    rows = []
    for (t, p, s), letters in points.items():
        for seed, m in enumerate(letters, start=1):
            rows.append({"theta_over_phi": t, "phi": p, "s_over_r": s, "mechanism": m, "E_m": 0.5, "E_K": 0.5,
                         "seed": seed})
    return pd.DataFrame(rows)


def test_each_point_is_a_bar_split_by_its_mechanism_frequencies_with_its_run_count():
    stats = point_statistics(table({(0.5, 30.0, 2.0): ["R", "R", "R"], (0.5, 30.0, 6.0): ["R", "P", "P", "I"],
                                    (1.0, 30.0, 2.0): ["B", "I", "I"], (1.0, 25.0, 2.0): ["I"] * 3}))
    fig, ax = plt.subplots()
    replicate_state_diagram(ax, stats, phi=30.0)
    filled = [p for p in ax.patches if p.get_fill()]
    width = 0.8 * 4.0  # the closest spacing of the sampled S/r at phi = 30
    colour = {tuple(v): k for k, v in ((m, matplotlib.colors.to_rgba(c)) for m, c in MECHANISM_COLOURS.items())}
    shares = sorted((p.get_x(), p.get_y(), colour[tuple(p.get_facecolor())], round(p.get_width() / width, 6))
                    for p in filled)
    h = 0.5 * 0.5
    assert shares == [(2.0 - width / 2, 0.5 - h / 2, "R", 1.0),
                      (2.0 - width / 2, 1.0 - h / 2, "B", round(1 / 3, 6)),
                      (2.0 - width / 2 + width / 3, 1.0 - h / 2, "I", round(2 / 3, 6)),
                      (6.0 - width / 2, 0.5 - h / 2, "R", 0.25),
                      (6.0 - width / 2 + width / 4, 0.5 - h / 2, "P", 0.5),
                      (6.0 - width / 2 + 3 * width / 4, 0.5 - h / 2, "I", 0.25)]
    assert sorted(t.get_text() for t in ax.texts) == ["3", "3", "4"]  # phi = 25 is not drawn
    plt.close(fig)


def test_a_phi_without_points_is_refused_by_name():
    stats = point_statistics(table({(0.5, 30.0, 2.0): ["R"]}))
    fig, ax = plt.subplots()
    with pytest.raises(ValueError, match="phi"):
        replicate_state_diagram(ax, stats, phi=35.0)
    plt.close(fig)
