"""The MuJoCo sim bridge: the challenge world, speaking only what the real robot speaks."""
