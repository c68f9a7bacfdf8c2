"""Shared by the pvpython checks of this directory: the leaves of a composite dataset."""


def leaves(obj, name=""):
    """(block name, dataset) of every leaf of a composite dataset."""
    if obj is None:
        return []
    if obj.IsA("vtkMultiBlockDataSet"):
        out = []
        for i in range(obj.GetNumberOfBlocks()):
            md = obj.GetMetaData(i)
            nm = md.Get(obj.NAME()) if md.Has(obj.NAME()) else ""
            out += leaves(obj.GetBlock(i), nm)
        return out
    if obj.IsA("vtkMultiPieceDataSet"):
        out = []
        for i in range(obj.GetNumberOfPieces()):
            out += leaves(obj.GetPiece(i), name)
        return out
    return [(name, obj)]
