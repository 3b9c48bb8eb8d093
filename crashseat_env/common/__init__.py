"""Ground floor: helpers every other layer may use (safe file writes, input checks, seeding, progress lines)."""
