"""Reconstruction from photos: ``python -m relightify.reconstruct PHOTO [PHOTO ...] --out DIR``.

One module per step: ``photo`` (reading any common image upright as sRGB uint8), detection
(``datagen.face_detect``), ``fit`` (the morphable model's pose, identity and expression from 68
landmarks; ``refine`` its photometric refinement; ``face_models`` and ``layout_map`` a user's
morphable model and its UV layout), ``unwrap`` (photo -> UV texels through the fitted mesh),
``maps`` (completion with ``relightify.complete`` and the maps at ``--tex-res``; ``albedo`` the
photo's detail in the diffuse albedo), ``export`` (maps, OBJ/MTL, glTF, Mitsuba scene),
``views`` and ``renders`` (renders, preview, turntable); ``texels`` holds the texel helpers
they share. ``pipeline`` runs them for a list of photos; no step imports it back.
"""
