"""Your own objects: import meshes and BOP model sets into a catalog folder (``tablesim objects ...``).

``add_objects(paths, catalog_dir, ...)`` and ``import_bop(models_dir, catalog_dir)`` (``tablesim.objects.importer``)
write a catalog with the built-in ``assets/`` layout; ``tablesim.catalog.load_catalog(catalog_dir)`` reads it.
Stable poses: ``tablesim.objects.stable``; symmetry detection: ``tablesim.objects.symmetry``; the picture of one
class (``tablesim objects show``): ``tablesim.objects.preview`` (imports MuJoCo).
"""

from tablesim.objects.importer import MAX_SIZE, MIN_SIZE, SYMMETRY_MODES, UNITS, add_objects, import_bop, read_mesh

__all__ = ["MAX_SIZE", "MIN_SIZE", "SYMMETRY_MODES", "UNITS", "add_objects", "import_bop", "read_mesh"]
