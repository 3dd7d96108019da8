from sixdof_jax.cli import console

console()
