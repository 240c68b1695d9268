"""Training of the four autoencoders and the latent UNet (``python -m relightify.train``)."""
