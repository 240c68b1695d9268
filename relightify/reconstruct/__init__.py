"""Reconstruction from photos: ``python -m relightify.reconstruct PHOTO [PHOTO ...] --out DIR``.

One module per step: ``photo`` (reading any common image upright as sRGB uint8), detection
(``datagen.face_detect``), ``fit`` (the morphable model's pose, identity and expression from 68
landmarks), ``unwrap`` (photo -> UV texels through the fitted mesh), completion
(``relightify.complete``), ``export`` (maps, OBJ/MTL, glTF, Mitsuba scene), ``views`` and
``outputs`` (renders, preview, turntable); ``pipeline`` runs them for a list of photos.
"""
