"""The FCGN-style grasp detection network (backbones, anchors, losses, detector, wrapper)."""

from perception.network.fcgn import FCGN, FCGNConfig, config_for
from perception.network.grasp_net import GraspNet

__all__ = ["FCGN", "FCGNConfig", "GraspNet", "config_for"]
