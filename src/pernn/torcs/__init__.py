"""Real TORCS in the loop: the bridge robot's Python side, tracks, races, episodes, collection."""
