import jax

# The unit tests compare against round-off-level references: run them in float64.
jax.config.update("jax_enable_x64", True)
