"""Landmark annotations as annotators' tools write them: any supported file or folder → face records, and back.

Formats (each read and written; Mien's own convention is 0-based pixel centres, x right, y down):

=====================  =============================  ============================================================
format                 files                          on disk
=====================  =============================  ============================================================
iBUG / 300-W ``.pts``  ``NAME.pts``                   ``x y`` per point, 1-based as menpo reads them (see
                                                      :mod:`engine.shapes.landmark_formats`)
LJSON v2 and v3        ``.ljson``, ``.json``          menpo / landmarker.io: ``[y, x]``, 0-based, ``null`` missing;
                                                      v3 (menpo ≥ 0.9) holds named groups
labelme                ``.json``                      one ``point`` shape per landmark, ``label`` = the point's name
                                                      (or number); the image's top-left *corner* is 0, so the first
                                                      pixel's centre is 0.5
COCO keypoints         ``.json`` (one for many)       ``[x, y, v]``, 0-indexed pixels; v = 0 no position, 1 placed
                                                      but not seen (occluded, or derived and unconfirmed), 2 visible
CSV                    ``.csv``                       ``index,name,x,y`` or ``x,y``, 0-based
dlib imglab XML        ``.xml`` (one for many)        ``<part name x y/>`` in ``<box>``, whole 0-based pixels
=====================  =============================  ============================================================

A :class:`FaceRecord` is what a file says about one face: its points in Mien's convention, the points' names when
the file gives them, the image it names. :func:`to_scheme` brings a record into a landmark scheme: by name where the
file's names are the scheme's (or a bundled scheme it derives from), else by point count (deriving, e.g. 68 →
face78); then the layout check (:meth:`engine.shapes.scheme.LandmarkScheme.check_layout`). :func:`read_annotations`
reads a file or a folder (dataset trees ``<person>/<expression>.pts``, flat ``<person>_<expression>.pts`` folders and
flat 300-W folders of ``NAME.jpg`` + ``NAME.pts``) and reports what it found, read and skipped (:class:`ReadReport`).

The work is done in :mod:`engine.shapes.annotation_reading` (files and folders → records),
:mod:`engine.shapes.annotation_schemes` (records → a scheme) and :mod:`engine.shapes.annotation_writing` (records →
files); this module is their public face.
"""

from __future__ import annotations

from engine.shapes.annotation_reading import (ANNOTATION_EXTENSIONS, IMAGE_EXTENSIONS, MAX_JSON_OBJECTS, FaceRecord,
                                              ReadReport, read_annotations, read_file, record_key, sniff_json)
from engine.shapes.annotation_schemes import check_in_scheme, labelled_scheme_shape, placed_points, to_scheme
from engine.shapes.annotation_writing import FORMATS, convert, dlib_part_names, generic_scheme

__all__ = ["ANNOTATION_EXTENSIONS", "FORMATS", "IMAGE_EXTENSIONS", "MAX_JSON_OBJECTS", "FaceRecord", "ReadReport",
           "check_in_scheme", "convert", "dlib_part_names", "generic_scheme", "labelled_scheme_shape",
           "placed_points", "read_annotations", "read_file", "record_key", "sniff_json", "to_scheme"]
