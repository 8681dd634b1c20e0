"""Runtime: the sensors -> EKF -> mission -> controller -> allocator loop, and campaigns."""
