"""The daemon's pipeline: plain stages (servo, supervisor) and the threaded runner."""
