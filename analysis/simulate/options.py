"""Every setting of the session simulator, in one dataclass."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from analysis.errors import WorkbenchError
from analysis.settings import setting, validate


@dataclass
class SimulationOptions:
    """Settings of :func:`analysis.simulate.simulate_session`.

    Attributes
    ----------
    fps : float
        Video frame rate and session frame rate (frames per second).
    image_size : tuple of int
        Width and height of both videos, pixels.
    camera_distance_mm : float
        Distance of each camera from the point it aims at.
    focal_px : float
        Nominal focal length, pixels.
    camera_angle_deg : float
        Angle between the two cameras' optical axes.
    camera_elevation_deg : float
        Height of the cameras above the aim point, as an angle.
    head_yaw_deg : float
        The speaker's face turns this far towards the right camera, so that one
        mouth corner (P2) is seen by both cameras and its mirror (P2b) by one.
    distortion : float
        Radial lens distortion magnitude (k1 = -distortion, k2 = 0.6 distortion).
    camera_jitter : bool
        Small random differences of placement and intrinsics between the cameras.
    right_start_frame : int
        Session frame at which the right camera's video starts (the left one starts at 0).
    noise_sigma : float
        Sensor noise, grey levels (standard deviation).
    blur_px : float
        Optical blur, Gaussian sigma in pixels.
    crf : int
        H.264 constant rate factor (0 lossless ... 51 worst; cameras ~18-23).
    head_motion : bool
        Involuntary head motion on or off.
    head_rotation_deg, head_translation_mm : float
        Peak head rotation about each axis and translation along each axis.
    occlusion_rate : float
        Occlusions of a face dot per view and second (each 2-8 frames long; 0 for none).
    dot_mm, helmet_dot_mm : float
        Diameters of the painted face dots and the helmet points, mm (6-12 px at 1 m).
    highlights : bool
        Draw specular highlights (distractors).
    labels : bool
        Write ``labels.json`` (hand-placed positions off by up to 1-2 px).
    label_error_px : float
        Largest error of a hand-placed label, pixels.
    voice : str
        eSpeak NG voice.
    rate_wpm, rate_jitter : float
        Mean speaking rate (words per minute) and its relative variation between words.
    pitch, pitch_jitter : float
        Mean pitch (eSpeak 0-100) and its variation between words.
    pause_s : tuple of float
        Range of the pauses between words, seconds.
    lead_s : float
        Silence before the first and after the last word, seconds.
    realisation_noise : float
        Multiplies the realisation noise of the planted targets (0: exact visemes).
    audio_in_video : bool
        Also put the sound (as the camera's microphone heard it) into each video file.
    interlaced : bool
        Write interlaced video as PAL cameras do: each video frame woven from two fields
        (top field first) at ``fps / 2`` frames per second; session frames are then fields
        (``fps`` per second) and ``session.json`` says ``"interlaced": true``.
    scene : int or None
        Draw the scene from the seeded distribution of :mod:`analysis.simulate.scenes`
        (helmet layout, camera angles and distance, frame rate, skin and lighting, the
        inside of the mouth, glints, dot sizes, speaking rate): those fields are replaced
        by the scene's draw. None: the fields as given.
    helmet_jitter_mm : float
        Each helmet point moved by this much (standard deviation per axis, mm) from the
        nominal layout: the session's own layout, written to its ``helmet.json``.
    camera_offset_deg : float
        The rig turned about the vertical: the left camera stands ``camera_angle_deg / 2 +
        camera_offset_deg`` from the midline, the right one ``camera_angle_deg / 2 -
        camera_offset_deg`` (asymmetric placement).
    skin_albedo : float
        Multiplies the brightness of the skin.
    light_azimuth_deg : float
        The light turned about the vertical.
    mouth_detail : bool
        Lower teeth, tongue and moist glints inside the mouth as it opens (bright blobs
        between the lips, distractors near P1 and P3).
    bar_edge_grey : float
        Grey level of the helmet bars' bright edge.
    """

    fps: float = setting(50.0, low=1, high=240, unit="frames/s", label="frame rate")
    image_size: tuple[int, int] = setting((720, 576), unit="px", label="image size")
    camera_distance_mm: float = setting(1000.0, above=200, unit="mm", label="camera distance")
    focal_px: float = setting(1800.0, above=50, unit="px", label="focal length")
    camera_angle_deg: float = setting(90.0, low=10, high=150, unit="degrees",
                                      label="angle between the cameras")
    camera_elevation_deg: float = setting(4.0, unit="degrees", label="camera elevation")
    head_yaw_deg: float = setting(15.0, unit="degrees", label="head yaw")
    distortion: float = setting(0.12, label="radial lens distortion, -k1")
    camera_jitter: bool = setting(True, label="camera jitter")
    right_start_frame: int = setting(3, low=0, label="session frame at which the right "
                                                     "video starts")
    noise_sigma: float = setting(2.0, low=0, unit="grey levels", label="sensor noise")
    blur_px: float = setting(0.7, low=0, unit="px", label="blur sigma")
    crf: int = setting(18, low=0, high=51, label="H.264 quality, 0 best - 51 worst")
    head_motion: bool = setting(True, label="head motion")
    head_rotation_deg: float = setting(2.5, low=0, unit="degrees", label="peak head rotation")
    head_translation_mm: float = setting(3.0, low=0, unit="mm", label="peak head translation")
    occlusion_rate: float = setting(0.05, low=0, label="dot occlusions per view and second")
    dot_mm: float = setting(4.5, above=0, unit="mm", label="painted dot diameter")
    helmet_dot_mm: float = setting(5.5, above=0, unit="mm", label="helmet point diameter")
    highlights: bool = setting(True, label="specular highlights")
    labels: bool = setting(True, label="labels.json (hand-placed labels)")
    label_error_px: float = setting(1.5, low=0, unit="px", label="largest label error")
    voice: str = setting("pt-br", label="eSpeak NG voice")
    rate_wpm: float = setting(165.0, low=80, high=400, unit="words per minute",
                              label="speaking rate")
    rate_jitter: float = setting(0.1, low=0, label="speaking rate variation")
    pitch: float = setting(45.0, low=0, high=100, label="pitch (eSpeak 0-100)")
    pitch_jitter: float = setting(8.0, low=0, label="pitch variation")
    pause_s: tuple[float, float] = setting((0.45, 0.8), unit="s", label="pauses between words")
    lead_s: float = setting(0.5, low=0, unit="s", label="silence before and after")
    realisation_noise: float = setting(1.0, low=0, label="scale of the realisation noise "
                                                         "of planted targets")
    audio_in_video: bool = setting(False, label="sound also in each video file")
    interlaced: bool = setting(False, label="interlaced video, two fields per frame "
                                            "(session frames are fields)")
    scene: int | None = setting(None, low=0, label="scene drawn from the scene distribution")
    helmet_jitter_mm: float = setting(0.0, low=0, unit="mm", label="helmet layout perturbation")
    camera_offset_deg: float = setting(0.0, low=-30, high=30, unit="degrees",
                                       label="rig turned off the midline")
    skin_albedo: float = setting(1.0, above=0, high=2, label="skin brightness")
    light_azimuth_deg: float = setting(0.0, low=-90, high=90, unit="degrees",
                                       label="light direction about the vertical")
    mouth_detail: bool = setting(False, label="teeth, tongue and glints inside the mouth")
    bar_edge_grey: float = setting(172.0, low=0, high=255, unit="grey levels",
                                   label="helmet bar edge brightness")

    def validate(self) -> "SimulationOptions":
        """Raise :class:`WorkbenchError` naming the first unusable setting; return self.

        The ranges are the fields' declarations (:func:`analysis.settings.validate`);
        the image size and the pause range are checked here.
        """
        validate(self, "simulation option")

        def bad(name, why):
            raise WorkbenchError(f"simulation option '{name}' {why}, got {getattr(self, name)!r}")
        w, h = self.image_size
        if w < 64 or h < 48 or w % 4 or h % 4:
            bad("image_size", "must be at least 64 x 48 with width and height multiples of 4")
        if not 0 <= self.pause_s[0] <= self.pause_s[1]:
            bad("pause_s", "must be an increasing pair of non-negative seconds")
        return self

    def to_dict(self) -> dict:
        """The options as a JSON object (tuples as lists), as stored in ``truth.json``."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Names of all the options, in declaration order."""
        return tuple(f.name for f in fields(cls))
