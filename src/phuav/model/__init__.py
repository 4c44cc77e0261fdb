"""The vehicle and its world: rigid body, rotors, environment, sensing, set-points."""
