"""Runs pycolmap's incremental mapper on a unicorrn-sfm database and prints what it built.

    python map_database.py DATABASE IMAGE_DIR OUTPUT_DIR

Prints JSON: the pycolmap version and, per reconstruction, the registered image names and
the number of 3D points. The database is mapped on a copy (pycolmap migrates a database
from before rigs and frames in place). Exit code 3 when pycolmap is missing.
"""

import json
import os
import shutil
import sys
import tempfile

try:
    import pycolmap
except ImportError as error:
    print(f"missing module: {error.name}", file=sys.stderr)
    sys.exit(3)


def main():
    database, image_dir, output_dir = sys.argv[1:4]
    with tempfile.TemporaryDirectory() as tmp:
        copy = os.path.join(tmp, "database.db")
        shutil.copyfile(database, copy)
        reconstructions = pycolmap.incremental_mapping(copy, image_dir, output_dir)
    out = []
    for _, rec in sorted(reconstructions.items()):
        names = sorted(rec.images[i].name for i in rec.reg_image_ids())
        out.append({"images": names, "points3D": rec.num_points3D()})
    print(json.dumps({"pycolmap": pycolmap.__version__, "reconstructions": out}))


if __name__ == "__main__":
    main()
