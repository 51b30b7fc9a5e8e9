"""The video-capture degradation model used by benchmarks and tests: jitter, drift, floating and
ground penetration, foot skating, flawed-frame bursts, and synthetic masks / keypoints / camera."""

from mjxrestore.degrade.bursts import BURST_KINDS
from mjxrestore.degrade.config import DegradeConfig, preset
from mjxrestore.degrade.core import degrade, degrade_arrays, planted
from mjxrestore.degrade.video import camera_path, detect_keypoints, render_masks

__all__ = ["BURST_KINDS", "DegradeConfig", "camera_path", "degrade", "degrade_arrays",
           "detect_keypoints", "planted", "preset", "render_masks"]
