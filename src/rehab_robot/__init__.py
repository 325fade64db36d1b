"""The robot side: the loop and every duty of the driver contract, once, over a
hardware backend (rehab_hardware)."""
