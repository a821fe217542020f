"""The runners floor: solving and running, in four rooms, each importing only those
below it (flight > studies > engine > backends; pyproject.toml checks it)."""
