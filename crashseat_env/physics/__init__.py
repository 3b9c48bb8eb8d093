"""The physics (knows nothing of Gymnasium): the ARL-TR-6892 seat-occupant model, its pulses, the simulator
step (NumPy reference and compiled kernel), the injury summary, batch rollouts, the Radau reference and ride
vibration."""
