name: vomkit
display_name: vomkit
contributions:
  commands:
    - id: vomkit.get_reader
      python_name: vomkit.napari.reader:get_reader
      title: Open a scan with vomkit (DICOM series, NRRD, NIfTI, MetaImage, TIFF folders, OME-Zarr)
    - id: vomkit.depth_cues
      python_name: vomkit.napari.widget:DepthCuesWidget
      title: Depth cues (vicinity shading and halos)
  readers:
    - command: vomkit.get_reader
      filename_patterns: ["*.nrrd", "*.nhdr", "*.nii", "*.nii.gz", "*.mha", "*.mhd"]
      accepts_directories: true
  widgets:
    - command: vomkit.depth_cues
      display_name: Depth cues
