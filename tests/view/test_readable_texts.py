"""The words and drawings a student reads: the margin, the arrows' geometry."""

from __future__ import annotations

import numpy as np
import pytest

from server.view.overlays.force_arrows import (
    MAX_ARROW_LENGTH,
    capped,
    side_offsets,
)
from server.view.panel.status_text import (
    FALL_MARGIN_SHARE,
    margin_bar_html,
    margin_text,
    margin_words,
)


@pytest.mark.parametrize(
    "force",
    [[0, 0, 440.0], [30.0, -20.0, 400.0], [0, 60.0, 0], [-5.0, 0, 0], [0, 0, 0]],
)
def test_side_offsets_stand_across_the_force(force: list[float]) -> None:
    (offset,) = side_offsets(np.array([force]), 0.035)
    assert np.linalg.norm(offset) == pytest.approx(0.035)
    f = np.asarray(force)
    if np.linalg.norm(f) > 0:
        assert abs(offset @ f) < 1e-9 * np.linalg.norm(f)  # across, not along


def test_capped_keeps_direction_and_short_arrows() -> None:
    segments = np.array(
        [[[0, 0, 0], [0, 0, 10.154]], [[1, 1, 0], [1.3, 1, 0.4]]], dtype=float
    )
    out = capped(segments)
    long = out[0, 1] - out[0, 0]
    assert np.linalg.norm(long) == pytest.approx(MAX_ARROW_LENGTH)
    assert long / np.linalg.norm(long) == pytest.approx([0, 0, 1])
    np.testing.assert_allclose(out[1], segments[1])


def test_margin_words_never_show_nonsense_numbers() -> None:
    # after a fall: a margin of −10154 N, −24 times the best
    text = margin_text(-10154.0, -24.0)
    assert "10154" not in text and "%" not in text and "outside" in text
    assert "fallen" in margin_bar_html(-10154.0, -24.0, fallen=True)
    assert "10154" not in margin_bar_html(-10154.0, -24.0, fallen=False)
    assert "outside" in margin_bar_html(-500.0, FALL_MARGIN_SHARE - 0.5, False)
    healthy = margin_bar_html(300.0, 0.8, fallen=False)
    assert "safe" in healthy and "300 N to spare" in healthy
    assert margin_words(0.3) == "fair" and margin_words(0.1) == "close to tipping"
    assert margin_words(float("nan")).startswith("none")
    # newtons to spare but a danger alert capped the share at 0: not "none"
    capped = margin_bar_html(36.0, 0.0, fallen=False)
    assert "at risk" in capped and "none" not in capped and "36 N to spare" in capped
    assert "none" in margin_bar_html(0.0, 0.0, fallen=False)
    assert margin_words(0.0, 36.0).startswith("at risk")
