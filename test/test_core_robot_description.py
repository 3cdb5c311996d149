"""core/robot_description.py and urdf/: the SRV02 with the flexible link as a URDF.

Truths: the file a URDF library (yourdfpy) parses — its movable joints, its forward kinematics
against the closed form of the pseudo-rigid link (end point at angle theta + alpha, radius L) —
and the model's constants (the link's inertia about the hub is eq. 41's Jl, the hub's is eq. 40's
Jeq, by the parallel-axis theorem on what the file says).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.plant import QuanserFlexLinkConstants
from egeso_smc_ros.core.robot_description import TIP_FRAME, FlexLinkGeometry, slfm_urdf, tip_position

yourdfpy = pytest.importorskip("yourdfpy")

URDF = Path(__file__).resolve().parents[1] / "urdf" / "srv02_flexible_link.urdf"


@pytest.fixture(scope="module")
def robot() -> object:
    return yourdfpy.URDF.load(str(URDF), build_scene_graph=True, load_meshes=False)


def test_the_committed_urdf_is_the_generated_one() -> None:
    assert URDF.read_text() == slfm_urdf(), "regenerate: python -m egeso_smc_ros.core.robot_description"


def test_movable_joints_are_the_ones_the_nodes_publish(robot: object) -> None:
    # The plant simulator and the bridge publish joint_states with name [servo, tip].
    assert robot.actuated_joint_names == ["servo", "tip"]
    assert [robot.joint_map[j].type for j in ("servo", "tip")] == ["revolute", "revolute"]


@pytest.mark.parametrize(
    "theta, alpha", [(0.0, 0.0), (0.523, 0.0), (0.523, -0.05), (-1.2, 0.3), (math.pi / 2, 0.1)]
)
def test_tip_forward_kinematics_is_the_closed_form(robot: object, theta: float, alpha: float) -> None:
    robot.update_cfg({"servo": theta, "tip": alpha})
    transform = robot.get_transform(TIP_FRAME, "base_link")
    np.testing.assert_allclose(transform[:3, 3], tip_position(theta, alpha), atol=1e-9)


def test_inertias_are_the_models(robot: object) -> None:
    k = QuanserFlexLinkConstants()
    link = robot.link_map["flexible_link"].inertial
    offset = link.origin[:3, 3]  # the bar's centre, at L/2 on its axis
    about_hub = link.inertia[2, 2] + link.mass * float(offset[0] ** 2 + offset[1] ** 2)
    assert about_hub == pytest.approx(k.Jl, rel=1e-5)
    assert offset[0] == pytest.approx(FlexLinkGeometry().link_length / 2)
    hub = robot.link_map["hub"].inertial
    assert hub.inertia[2, 2] == pytest.approx(k.Jeq, rel=1e-5)


def test_a_non_positive_length_is_refused_by_name() -> None:
    with pytest.raises(ConfigurationError, match=r"geometry\.link_length"):
        slfm_urdf(geometry=FlexLinkGeometry(link_length=0.0))
