"""NIR LED detection in camera frames (the receiver's layout is not known here)."""

from .detect import REASONS, DetectionInfo, Detections, DetectorConfig, background_map, check_frame, detect_leds, load_frame

__all__ = ["REASONS", "DetectionInfo", "Detections", "DetectorConfig", "background_map", "check_frame", "detect_leds",
           "load_frame"]
