"""Reads unicorrn-sfm's outputs with the real readers and prints what they see as JSON.

    python read_outputs.py DATABASE FEATURES_H5 MATCHES_H5 NAME0:NAME1 [NAME0:NAME1 ...]

The COLMAP database is read through pycolmap (on a copy: opening a database from before
rigs and frames migrates it in place); the .h5 files through h5py, looking pairs up the way
hloc's `find_pair` / `get_matches` do. Floats are printed as their IEEE bit patterns
(float32 keypoints as uint32, float64 matrices as uint64, float16 scores as uint16) so that
the Rust test compares them exactly. Exit code 3 when pycolmap or h5py is missing.
"""

import json
import os
import shutil
import sys
import tempfile

try:
    import h5py
    import numpy as np
    import pycolmap
except ImportError as error:  # the Rust test skips (or fails) on exit code 3
    print(f"missing module: {error.name}", file=sys.stderr)
    sys.exit(3)


def bits(array, dtype, view):
    return np.ascontiguousarray(np.asarray(array, dtype=dtype)).view(view).tolist()


def read_colmap(path, pairs):
    with tempfile.TemporaryDirectory() as tmp:
        copy = os.path.join(tmp, "database.db")
        shutil.copyfile(path, copy)
        db = pycolmap.Database.open(copy)
        try:
            cameras = {
                str(camera_id): {
                    "model": str(camera.model.name),
                    "width": int(camera.width),
                    "height": int(camera.height),
                    "params": bits(camera.params, np.float64, np.uint64),
                }
                for camera_id, camera in (
                    (c.camera_id, c) for c in db.read_all_cameras()
                )
            }
            images = {}
            ids = {}
            for image in db.read_all_images():
                ids[image.name] = image.image_id
                keypoints = db.read_keypoints(image.image_id)
                images[image.name] = {
                    "id": int(image.image_id),
                    "camera_id": int(image.camera_id),
                    "keypoints": bits(keypoints[:, :2], np.float32, np.uint32),
                }
            out_pairs = []
            for name0, name1 in pairs:
                id0, id1 = ids[name0], ids[name1]
                entry = {"pair": [name0, name1]}
                entry["matches"] = db.read_matches(id0, id1).astype(np.int64).tolist()
                if db.exists_two_view_geometry(id0, id1):
                    tvg = db.read_two_view_geometry(id0, id1)
                    entry["config"] = int(tvg.config)
                    entry["inlier_matches"] = (
                        np.asarray(tvg.inlier_matches).astype(np.int64).tolist()
                    )
                    entry["F"] = (
                        None if tvg.F is None else bits(tvg.F, np.float64, np.uint64)
                    )
                out_pairs.append(entry)
            return {
                "pycolmap": pycolmap.__version__,
                "cameras": cameras,
                "images": images,
                "pairs": out_pairs,
            }
        finally:
            db.close()


def read_hloc(features_path, matches_path, pairs):
    features = {}
    with h5py.File(features_path, "r", libver="latest") as fd:
        names = []
        fd.visititems(
            lambda _, obj: names.append(obj.parent.name.strip("/"))
            if isinstance(obj, h5py.Dataset)
            else None
        )
        for name in sorted(set(names)):
            keypoints = fd[name]["keypoints"]
            size = fd[name]["image_size"]
            features[name] = {
                "keypoints_dtype": str(keypoints.dtype),
                "keypoints": bits(keypoints[()], np.float32, np.uint32),
                "image_size_dtype": str(size.dtype),
                "image_size": np.asarray(size[()]).tolist(),
            }
    matches = []
    with h5py.File(matches_path, "r", libver="latest") as fd:
        for name0, name1 in pairs:
            key0 = "/".join((name0.replace("/", "-"), name1.replace("/", "-")))
            key1 = "/".join((name1.replace("/", "-"), name0.replace("/", "-")))
            reverse = key0 not in fd
            grp = fd[key1 if reverse else key0]
            m0 = grp["matches0"]
            s0 = grp["matching_scores0"]
            idx = np.where(m0[()] != -1)[0]
            pairs_idx = np.stack([idx, m0[()][idx]], -1)
            if reverse:
                pairs_idx = np.flip(pairs_idx, -1)
            matches.append(
                {
                    "pair": [name0, name1],
                    "matches0_dtype": str(m0.dtype),
                    "scores_dtype": str(s0.dtype),
                    "matches0_len": int(m0.shape[0]),
                    "matches": pairs_idx.astype(np.int64).tolist(),
                    "scores": bits(s0[()][idx], np.float16, np.uint16),
                }
            )
    return {"h5py": h5py.__version__, "features": features, "matches": matches}


def main():
    database, features, matches_path = sys.argv[1:4]
    pairs = [tuple(p.split(":", 1)) for p in sys.argv[4:]]
    print(
        json.dumps(
            {
                "colmap": read_colmap(database, pairs),
                "hloc": read_hloc(features, matches_path, pairs),
            }
        )
    )


if __name__ == "__main__":
    main()
