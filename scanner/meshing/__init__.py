"""After the views: their clouds merged into one (scanner.meshing.merge) and a surface
reconstructed from it (scanner.meshing.surface). Open3D does the heavy parts; it is
imported only when these run."""
