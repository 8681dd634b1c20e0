"""Perception: the ORB panel detector (§4.1)."""
