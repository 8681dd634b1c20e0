"""Control: PID cascade with feed-forward, CasADi MPC, LOS guidance, thruster allocation."""
