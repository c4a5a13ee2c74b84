"""The object catalogue: one folder per object (metadata YAML + mesh) and the loader every other part uses."""
