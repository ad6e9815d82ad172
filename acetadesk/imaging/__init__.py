"""CT in: DICOM series and volume files read into one `Volume` in Hounsfield units, slices for the views."""
