"""The dataset command's parts, one concern per module (the command is ``datagen.render_uv``).

- ``config``: ``RenderUVConfig`` (the command's options) and ``DatasetError``;
- ``plan``: the seed streams, the splits and every sample's envmap, rotation, exposure, seed;
- ``inputs``: environment maps and subjects, read and validated before anything is written;
- ``sample``: one subject's maps (skin-tone augmentation), rendering and atomically writing its
  samples, ``is_done`` and the cleanup of dead processes' temporary folders;
- ``pack``: the packed arrays and ``manifest.json`` of a complete dataset.

Nothing here imports ``datagen.render_uv``.
"""
