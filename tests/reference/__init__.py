"""Python reference implementations that the compiled maths is compared with, at stated
tolerances (never bit for bit)."""
