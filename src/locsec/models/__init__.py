"""The world: the network and its nodes, dynamics and robots, nominal policies, safety zones and
limits, the mission, the plant."""
