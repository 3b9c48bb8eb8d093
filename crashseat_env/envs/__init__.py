"""The Gymnasium environments (single and native vector, crash and ride-and-crash), their rendering and the
Stable-Baselines3 adapter (the one module here that knows SB3)."""
