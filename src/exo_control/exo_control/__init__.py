"""Joint controllers (PSMC, PID) as a pure library, and the controller node."""
