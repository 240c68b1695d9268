"""The bottom floor shared by every layer (beside ``mitsuba_backend``, below ``envmaps``).

- ``uvmaps.conventions``: the quadruple's maps, channel slices, colour spaces and ranges, the
  camera encoding of ``T``, sRGB, the normal encoding and the networks' [-1, 1] space;
- ``uvmaps.image_io``: EXR and PNG files, written atomically;
- ``uvmaps.figures``: labelled image grids (contact sheets) for every command that draws one;
- ``uvmaps.dataset_id``: a dataset folder's content hash (``dataset_sha256``), which the
  dataset command prints and training records.

Nothing here imports mitsuba or torch.
"""
