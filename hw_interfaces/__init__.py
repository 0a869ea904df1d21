"""Hardware adapters (CRTK names), simulated backends, safety layer, logs."""
