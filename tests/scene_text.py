"""The smallest valid scene file, as TOML text, for tests that edit one field of it (the
bad-input catalog, the scene-format tests): one unlit triangle seen from z = 2."""


def minimal_scene(size: int = 32) -> str:
    """A valid scene file of ``size`` x ``size`` pixels; its fields appear one per line, so
    a test can ``replace`` one exactly."""
    return f"""topic = "t"
[image]
width = {size}
height = {size}
[camera]
eye = [0, 0, 2]
target = [0, 0, 0]
[materials.m]
type = "unlit"
[[meshes]]
name = "tri"
primitive = "triangles"
material = "m"
positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
indices = [[0, 1, 2]]
"""
