"""Gymnasium wrappers adapted to kmpgym's environments."""

from kmpgym.wrappers.record_video import RecordVideo

__all__ = ["RecordVideo"]
