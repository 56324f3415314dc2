import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, Scene
from neucf_hw.camera.corners import find_table_corners, order_corners
from neucf_hw.camera.errors import TableNotFoundError

from camera_scenes import CAMERAS


@pytest.mark.parametrize("name", list(CAMERAS))
def test_auto_corners_within_2px(renderers, name):
    # a ball hides the top-right corner, another sits on the bottom edge, the arm crosses it
    scene = Scene(beacons=[Ball("stop", 1.0, 46.0), Ball("target", 45.0, 2.0), Ball("target", 27.0, 35.0)],
                  end_effector_cm=(26.0, 4.0))
    out = renderers[name].render(scene)
    corners = find_table_corners(out.image)
    err = np.linalg.norm(corners - out.table_corners_px, axis=1)
    assert err.max() <= 2.0, err


def test_order_rule_bottom_edge_right_end_first():
    # a quad given in an arbitrary cyclic order and direction
    br, bl, tl, tr = [900, 800], [300, 820], [320, 200], [880, 180]
    for q in ([tl, tr, br, bl], [bl, br, tr, tl]):
        assert np.array_equal(order_corners(np.array(q, float)), np.array([br, bl, tl, tr], float))
    assert np.array_equal(order_corners(np.array([br, bl, tl, tr], float), quarter_turns=1),
                          np.array([bl, tl, tr, br], float))


def test_no_table_is_a_clear_error():
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, (1080, 1920, 3), dtype=np.uint8)
    with pytest.raises(TableNotFoundError, match="no table"):
        find_table_corners(noise)
    with pytest.raises(TableNotFoundError):
        find_table_corners(np.zeros((1080, 1920, 3), np.uint8))
