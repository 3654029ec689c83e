"""evaluate's report: the top view's legend, the baseline beside the policy."""

from __future__ import annotations

import numpy as np


def test_the_top_view_has_a_legend_naming_every_mark(tmp_path):
    import matplotlib.pyplot as plt

    from vslearn.report.figures import save_top_view, top_view_figure
    from vslearn.world import SoccerWorld, load_world_profile

    world = SoccerWorld(load_world_profile("sim"), seed=1, images=False)
    world.reset("pass_shoot")
    trails = {k: np.array([[world.truth[k]["x"], world.truth[k]["y"]]] * 2) for k in ("ball",)}
    img = world.render_top_view(trails=trails)
    fig = top_view_figure(img)
    try:
        legend = fig.axes[0].get_legend()
        assert legend is not None
        labels = " | ".join(t.get_text() for t in legend.get_texts())
        for word in ("passer", "shooter", "ball", "goal", "path", "heading", "camera"):
            assert word in labels, (word, labels)
    finally:
        plt.close(fig)
    path = save_top_view(tmp_path / "top.png", img)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
