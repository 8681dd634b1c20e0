"""Contracts between the layers: measurements, the vehicle interface."""

from .controller import Controller, ForceRequest, Request, VelocityRequest, WaypointRequest
from .detection import PanelDetection
from .measurements import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    Measurement,
    ThrusterCommand,
    UsblMeasurement,
)
from .vehicle import VehicleInterface

__all__ = [
    "AhrsMeasurement",
    "Controller",
    "ForceRequest",
    "Request",
    "VelocityRequest",
    "WaypointRequest",
    "CameraFrame",
    "DepthMeasurement",
    "DvlMeasurement",
    "GpsMeasurement",
    "Measurement",
    "PanelDetection",
    "ThrusterCommand",
    "UsblMeasurement",
    "VehicleInterface",
]
