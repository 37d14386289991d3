"""Point-cloud file formats, one module each, read as numeric per-point tables (rfdnet.data.io).

Every reader is `read(path, xyz_only) -> (N, C) array`: with `xyz_only` only x, y, z (or the first
three columns) in float32 where that is exact, else float64; without, every numeric column in
float64, x, y, z first. Readers check each size a header claims against the bytes the file has
before they allocate for it, and raise InputError for anything malformed. The caller (io.py)
checks the path and the point values.

  ply.py     PLY ascii and binary (also the ScanNet mesh reader's header and element layout)
  pcd.py     PCD ascii and binary
  text.py    OBJ, OFF, XYZ / TXT / CSV, and the line-streaming number parser the ascii formats share
  npy.py     NPY, NPZ (also the scene and shape files' loader)
  binary.py  fixed-size records read in chunks, columns picked out
"""
