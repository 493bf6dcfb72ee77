"""In-person robot sessions (SPEC §6): the robot's policy service, the experimenter's trial
runner, the simulated lab and the ROS bridge. The web game's move path is not used here."""
