"""CiA 402 drives over CANopen: the robot side's canopen backend and emulated drives."""
