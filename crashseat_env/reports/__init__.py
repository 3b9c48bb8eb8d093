"""The commands that measure and write: scores with their provenance, the results and ride tables, the
validation and reproduction reports, and episode animations."""
