"""Every setting of the session simulator, in one dataclass."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from analysis.errors import WorkbenchError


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
    """

    fps: float = 50.0
    image_size: tuple[int, int] = (720, 576)
    camera_distance_mm: float = 1000.0
    focal_px: float = 1800.0
    camera_angle_deg: float = 90.0
    camera_elevation_deg: float = 4.0
    head_yaw_deg: float = 15.0
    distortion: float = 0.12
    camera_jitter: bool = True
    right_start_frame: int = 3
    noise_sigma: float = 2.0
    blur_px: float = 0.7
    crf: int = 18
    head_motion: bool = True
    head_rotation_deg: float = 2.5
    head_translation_mm: float = 3.0
    occlusion_rate: float = 0.05
    dot_mm: float = 4.5
    helmet_dot_mm: float = 5.5
    highlights: bool = True
    labels: bool = True
    label_error_px: float = 1.5
    voice: str = "pt-br"
    rate_wpm: float = 165.0
    rate_jitter: float = 0.1
    pitch: float = 45.0
    pitch_jitter: float = 8.0
    pause_s: tuple[float, float] = (0.45, 0.8)
    lead_s: float = 0.5
    realisation_noise: float = 1.0
    audio_in_video: bool = False
    interlaced: bool = False

    def validate(self) -> "SimulationOptions":
        """Raise :class:`WorkbenchError` naming the first unusable setting; return self."""
        def bad(name, why):
            raise WorkbenchError(f"simulation option {name}={getattr(self, name)!r}: {why}")
        if not 1 <= self.fps <= 240:
            bad("fps", "must be between 1 and 240")
        w, h = self.image_size
        if w < 64 or h < 48 or w % 4 or h % 4:
            bad("image_size", "width and height must be at least 64 x 48 and multiples of 4")
        if self.camera_distance_mm <= 200:
            bad("camera_distance_mm", "must be more than 200 mm")
        if self.focal_px <= 50:
            bad("focal_px", "must be more than 50 px")
        if not 10 <= self.camera_angle_deg <= 150:
            bad("camera_angle_deg", "must be between 10 and 150 degrees")
        if self.right_start_frame < 0:
            bad("right_start_frame", "must be >= 0")
        if not 0 <= self.crf <= 51:
            bad("crf", "must be between 0 and 51")
        for name in ("noise_sigma", "blur_px", "occlusion_rate", "head_rotation_deg",
                     "head_translation_mm", "label_error_px", "realisation_noise", "rate_jitter",
                     "pitch_jitter", "lead_s"):
            if getattr(self, name) < 0:
                bad(name, "must not be negative")
        if not (self.dot_mm > 0 and self.helmet_dot_mm > 0):
            bad("dot_mm", "dot sizes must be positive")
        if not 80 <= self.rate_wpm <= 400:
            bad("rate_wpm", "must be between 80 and 400 words per minute")
        if not 0 <= self.pitch <= 100:
            bad("pitch", "must be between 0 and 100")
        if not 0 <= self.pause_s[0] <= self.pause_s[1]:
            bad("pause_s", "must be an increasing pair of non-negative seconds")
        return self

    def to_json(self) -> dict:
        """The options as a JSON object (tuples as lists), as stored in ``truth.json``."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Names of all the options, in declaration order."""
        return tuple(f.name for f in fields(cls))
