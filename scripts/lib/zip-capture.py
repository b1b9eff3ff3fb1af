"""Zips a synthetic capture folder for upload, its ground truth (gt/) left out as a real capture has none.
Usage: python3 scripts/lib/zip-capture.py CAPTURE_DIR OUT.zip"""
import os
import sys
import zipfile

src, out = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
    for root, _, files in os.walk(src):
        for f in files:
            rel = os.path.relpath(os.path.join(root, f), src)
            if not rel.startswith("gt" + os.sep):
                z.write(os.path.join(root, f), rel)
