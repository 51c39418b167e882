"""The same scene rendered by VTK, for the side-by-side benchmark.

Builds a vtkImageData from a vomkit Volume, a vtkVolumeProperty from a vomkit
TransferFunction (opacity per unit distance = one voxel of the finest axis, as vomkit's),
and a camera equal to vomkit's, then renders offscreen (EGL on llvmpipe here) with
``vtkFixedPointVolumeRayCastMapper`` or ``vtkGPUVolumeRayCastMapper``.
"""

from __future__ import annotations

import os
import time

import numpy as np

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def _vtk():
    import vtk  # noqa: F401  (the whole package: mappers, rendering, EGL window)
    from vtk.util import numpy_support

    return vtk, numpy_support


class VtkScene:
    """A VTK pipeline for one vomkit scene; ``render()`` returns (H, W, 3) float in [0, 1]."""

    def __init__(self, volume, tf, camera, size, raycast, shading, background, mapper="fixed"):
        vtk, nps = _vtk()
        from vomkit.camera import view_frame

        width, height = size
        data = np.ascontiguousarray(volume.data)
        image = vtk.vtkImageData()
        nz, ny, nx = data.shape
        image.SetDimensions(nx, ny, nz)
        spacing = volume.spacing
        image.SetSpacing(*spacing)
        image.SetOrigin(0.0, 0.0, 0.0)
        arr = nps.numpy_to_vtk(data.ravel(), deep=True)
        image.GetPointData().SetScalars(arr)
        self._keep = (data, arr)

        # Voxel (i, j, k) -> world is the affine; VTK places i * spacing, so the user matrix
        # is the affine with the spacing divided out.
        user = np.array(volume.affine, dtype=np.float64)
        user[:3, :3] = user[:3, :3] / np.asarray(spacing)[None, :]
        matrix = vtk.vtkMatrix4x4()
        for r in range(4):
            for c in range(4):
                matrix.SetElement(r, c, float(user[r, c]))

        color = vtk.vtkColorTransferFunction()
        for v, r, g, b in tf.color_points:
            color.AddRGBPoint(v + tf.shift, r, g, b)
        opacity = vtk.vtkPiecewiseFunction()
        for v, a in tf.opacity_points:
            opacity.AddPoint(v + tf.shift, a)
        prop = vtk.vtkVolumeProperty()
        prop.SetColor(color)
        prop.SetScalarOpacity(opacity)
        prop.SetScalarOpacityUnitDistance(min(spacing))
        prop.SetInterpolationTypeToLinear()
        if shading.enabled:
            prop.ShadeOn()
            prop.SetAmbient(shading.ambient)
            prop.SetDiffuse(shading.diffuse)
            prop.SetSpecular(shading.specular)
            prop.SetSpecularPower(shading.shininess)
        else:
            prop.ShadeOff()

        if mapper == "fixed":
            m = vtk.vtkFixedPointVolumeRayCastMapper()
            m.SetNumberOfThreads(os.cpu_count() or 1)
            m.SetImageSampleDistance(1.0)
            m.SetAutoAdjustSampleDistances(False)
        else:
            m = vtk.vtkGPUVolumeRayCastMapper()
            m.SetAutoAdjustSampleDistances(False)
        m.SetSampleDistance(raycast.sample_distance * min(spacing))
        m.SetInputData(image)
        vol = vtk.vtkVolume()
        vol.SetMapper(m)
        vol.SetProperty(prop)
        vol.SetUserMatrix(matrix)

        ren = vtk.vtkRenderer()
        ren.AddVolume(vol)
        ren.SetBackground(*background)
        ren.AutomaticLightCreationOff()
        light = vtk.vtkLight()
        light.SetLightTypeToHeadlight()
        ren.AddLight(light)
        win = vtk.vtkRenderWindow()
        win.SetOffScreenRendering(1)
        win.SetSize(width, height)
        win.AddRenderer(ren)

        frame = view_frame(camera, volume.bounds_world())
        cam = ren.GetActiveCamera()
        cam.SetFocalPoint(*frame.center)
        cam.SetPosition(*(frame.center - frame.distance * frame.forward))
        cam.SetViewUp(*frame.up)
        if frame.perspective:
            cam.ParallelProjectionOff()
            cam.SetViewAngle(float(np.degrees(2 * np.arctan(frame.half_height / frame.distance))))
        else:
            cam.ParallelProjectionOn()
            cam.SetParallelScale(frame.half_height)
        ren.ResetCameraClippingRange()
        self.win, self.ren, self.mapper = win, ren, m
        self.size = size

    def render(self) -> np.ndarray:
        vtk, nps = _vtk()
        self.win.Render()
        grab = vtk.vtkWindowToImageFilter()
        grab.SetInput(self.win)
        grab.ReadFrontBufferOff()
        grab.Update()
        img = grab.GetOutput()
        w, h, _ = img.GetDimensions()
        arr = nps.vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[..., :3]
        return np.flipud(arr).astype(np.float64) / 255.0

    def time_frame(self) -> float:
        t = time.perf_counter()
        self.win.Render()
        return time.perf_counter() - t
