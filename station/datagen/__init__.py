"""Data generation: synthetic Cornell-format datasets, domain randomization, template libraries."""
