"""Readers and writers of motion file formats; `mjxrestore.motion.io.load_clip` picks among them."""
