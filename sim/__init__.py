"""sim: the ARIES AUV steering model, its controllers, scenarios and the SIL processes."""
