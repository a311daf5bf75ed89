"""A device-level virtual Parrot AR.Drone 2.0 that the firmware's drone HAL talks to unchanged:
the motor board and the navigation board on pseudo-terminals, the GPIO and the clock behind an
interposer, and a rigid-body plant. Written from /work/shared/target/ardrone2.md (`facts.py`);
it imports nothing from the firmware."""
