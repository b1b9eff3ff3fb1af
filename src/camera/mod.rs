//! OpenCV pinhole camera: projection, pixel rays and depth, and REC-MV's camera.npz convention.
//! Camera axes are OpenCV's: x right, y down, z forward.
