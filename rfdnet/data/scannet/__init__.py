"""ScanNet v2 + Scan2CAD + ShapeNet converters: `ply` reads the meshes, `scan2cad` the alignments and
their boxes, `convert` writes scenes, shapes, splits and the report (`prepare_scannet`)."""
