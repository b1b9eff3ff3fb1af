//! Captures: the recmv capture bundle (folder, .zip, .tar.gz) and REC-MV's dataset layout, validated.
//! Every problem is reported at once, each with the file and field it concerns.
