import json

from hydra import compose, initialize_config_dir

from tdcr_mdn.cli import CONF_DIR, demo
from tests.helpers.headline import check_headline


def test_demo_writes_figure_and_summary(tmp_path):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(
            "demo",
            overrides=[
                f"paths.root_dir={tmp_path}",
                "configurations_mm=[[0,0,0,0],[6,0,0,0],[0,0,0,8]]",
            ],
        )
    summary = demo.run(cfg)
    png = tmp_path / "reports" / "robot_demo.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    on_disk = json.loads((tmp_path / "reports" / "robot_demo.json").read_text())
    headline = check_headline(tmp_path / "reports" / "robot_demo.json")
    assert headline["configurations"] == headline["converged"] == len(on_disk["converged"])
    assert on_disk == summary
    assert all(summary["converged"])
    tips = summary["tip_positions_m"]
    # Gravity sags the unactuated robot a little; pulling tendon 0 bends it towards +x.
    assert abs(tips[0][2] - 0.2) < 0.01
    assert tips[1][0] > tips[0][0] + 0.01
