"""The board emulator: the simulator playing the vehicle's boards on loopback."""
