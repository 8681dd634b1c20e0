"""Contracts between the layers: measurements, the vehicle interface."""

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
from .controller import Controller, ForceRequest, Request, VelocityRequest, WaypointRequest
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
    "ThrusterCommand",
    "UsblMeasurement",
    "VehicleInterface",
]
