"""Mesh files: binary PLY, OBJ with MTL and a texture atlas, binary STL and glTF binary
(.glb); ``scanner.export.writers`` picks the writer by format name. Each writes its
files atomically (scanner.files): a failed write leaves no half file behind."""
