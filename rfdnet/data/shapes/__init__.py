"""CAD shape libraries: ShapeNet-style watertight, canonical, sampled shapes from CAD sources.

`library` runs imports and serves shapes to rooms (`LibrarySource`); `sweethome3d`, `shapenet` and
`meshes` turn a catalogue, a ShapeNetCore tree or a folder of meshes into import items;
`canonical` and `watertight` are the geometry every model goes through.
"""
