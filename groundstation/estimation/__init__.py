"""State estimation: position, velocity and a disturbance from mocap poses."""
