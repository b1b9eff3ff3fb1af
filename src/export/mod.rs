//! Export of garment sequences: animated glTF (.glb), canonical OBJ, per-frame OBJ in REC-MV's layout.
//! One mesh per garment, one topology across frames.
