<?xml version="1.0"?>
<opencv_storage>
<viff000_matrix type_id="opencv-matrix"><rows>3</rows><cols>4</cols><dt>d</dt><data>1 0 0 0 0 1 0 0 0 0 1 0</data></viff000_matrix>
</opencv_storage>
