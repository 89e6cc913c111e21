"""Synthetic KITTI: a procedural street, driven through and recorded in the real KITTI layouts.

What it simulates: a car driving a curved street (lane markings, kerbs, facades, poles, parked
cars) with moving traffic (cars ahead in the ego lane, oncoming cars), seen by the rectified
colour stereo pair (exposure drift and auto-exposure steps, vignetting, sensor noise) and a
64-beam spinning LiDAR, with the oxts/IMU packets, timestamps and calibration files of a KITTI
raw drive and an odometry copy. Knobs of :class:`Inconsistency` make the photometry
inconsistent between frames (i.i.d. exposure, exposure ramps, light blobs) or change the
traffic (no cars, three times as many). It writes, deterministically from a seed, a small data
set that the KITTI readers (:mod:`examples.kitti.formats`) and the rest of the pipeline consume
exactly as they would the real thing, plus the ground truth that real KITTI does not have
(dense depth, moving-object masks, exact poses)::

    python -m examples.kitti.synthetic --out /tmp/kitti_synth --frames 200 --size 375 1242
    python -m examples.kitti.synthetic --out /tmp/hard --exposure 0.5 --exposure-gradient 0.3 \\
        --light-blobs 0.3 --cars many

or from Python::

    from examples.kitti.synthetic import Inconsistency, generate
    data = generate("/tmp/kitti_synth", frames=12, size=(64, 208), seed=0)
    data.raw_root, data.test_split, data.gt_dir
    hard = generate("/tmp/hard", frames=12, size=(64, 208),
                    inconsistency=Inconsistency(exposure=0.5, light_blobs=0.3, cars="none"))

Layout written under ``out`` (``<date>`` defaults to ``2011_09_26``, ``<drv>`` is
``<date>_drive_0001_sync`` for the training drive and ``<date>_drive_0002_sync`` for the
test drive; with ``passes=N`` / ``--passes N`` the training street is driven N times, the
extra passes ``_drive_0003_sync``, ``_drive_0004_sync``, ... with their own speed, lane offset
and traffic, all in the training split; ``streets=N`` / ``--streets N`` adds training streets of
their own, numbered after the first street's drives)::

    raw/<date>/calib_cam_to_cam.txt       S/K/D/R/T/S_rect/R_rect/P_rect_0{0..3}
    raw/<date>/calib_velo_to_cam.txt      R, T (velodyne -> unrectified cam 0), delta_f, delta_c
    raw/<date>/calib_imu_to_velo.txt      R, T (IMU -> velodyne)
    raw/<date>/<drv>/image_02/data/%010d.png         left colour (uint8 RGB PNG, H x W)
    raw/<date>/<drv>/image_02/timestamps.txt
    raw/<date>/<drv>/image_03/data/%010d.png         right colour
    raw/<date>/<drv>/image_03/timestamps.txt
    raw/<date>/<drv>/velodyne_points/data/%010d.bin  float32 (x, y, z, reflectance) rows
    raw/<date>/<drv>/velodyne_points/timestamps{,_start,_end}.txt
    raw/<date>/<drv>/oxts/data/%010d.txt             30 values per packet
    raw/<date>/<drv>/oxts/{timestamps.txt,dataformat.txt}
    odometry/sequences/00/{image_2,image_3}/%06d.png  colour, hard links to the training drive
    odometry/sequences/00/velodyne/%06d.bin
    odometry/sequences/00/{calib.txt,times.txt}       P0..P3, Tr (velodyne -> rectified cam 0)
    odometry/sequences/09/...                         the same for the test drive
    odometry/poses/{00,09}.txt                        rectified cam 0 to world, first = identity
    splits/eigen/test_files.txt                       test drive, frames 1 .. n-2, side "l"
    splits/eigen_zhou/train_files.txt                 training drive, frames 1 .. n-2 minus val
    splits/eigen_zhou/val_files.txt                   every 10th of those frames
    gt/<drv>/%010d.npz      depth (H, W) float16: camera-z depth of image_02, 0 = sky or > 1 km;
                            moving (H, W) bool: pixels of image_02 that see a moving car
    gt/<drv>/trajectory.npz times (n,), T_w_imu, T_w_velo, T_w_cam0 (rectified), T_w_cam2,
                            T_w_cam3 (n, 4, 4), K_02, K_03 (3, 3), gain_02, gain_03 (n,),
                            T_w_cars (n, m, 4, 4) of the moving cars (m = 0: none); only
                            with the knob on: ramp_angle_0{2,3} (n,) exposure-ramp
                            directions (rad), light_blobs_0{2,3} (n, 3, 4) blobs (x, y,
                            sigma in pixels, signed amplitude)
    inconsistency.json      the Inconsistency knobs (``Inconsistency(**json.load(f))``)

The world frame of ``trajectory.npz`` is the oxts one: East-North-Up axes with the first IMU
position at the origin, i.e. the frame in which the KITTI devkit / pykitti oxts poses come out
(``T_w_imu`` of frame 0 has zero translation and the true heading as its rotation).
The scene: a curved road with lane markings, kerbs and paving, facades with irregular windows,
brick and posters, poles, parked cars, two cars driving ahead in the ego lane and oncoming cars
(moving independently of the camera), per-frame exposure changes (smooth drift and
auto-exposure steps, different for the two cameras), vignetting and sensor noise. Rendering is
analytic ray casting (ground plane + oriented boxes) with trilinear mip-mapped textures; the
LiDAR is a 64-beam spinning scanner (+2 deg .. -24.8 deg) ray cast in the same scene and time.

The photometric inconsistency is set by :class:`Inconsistency` (``generate(...,
inconsistency=...)``, flags ``--exposure``, ``--exposure-gradient``, ``--light-blobs``,
``--cars``); the defaults are the data above, byte for byte: ``exposure`` (i.i.d. gains within
[1/(1+e), 1+e] instead of the drift), ``exposure_gradient`` (a linear ramp spanning [1-g, 1+g]
in a random direction each frame), ``light_blobs`` (3 Gaussian blobs of gain 1 +- l each
frame), ``cars`` (``"default"``, ``"none"``, ``"many"``: 3x, in platoons of three). Each knob
has its own random stream per (seed, drive, frame) and applies to both cameras with separate
draws.

The package: :mod:`.scene` (textures, road, boxes, traffic: :func:`~.scene.build_scene`),
:mod:`.render` (the ray caster: camera views, LiDAR scans, camera response) and
:mod:`.generator` (drives, frames and the files: :func:`generate`); ``python -m
examples.kitti.synthetic`` is :func:`main`.
"""


from examples.kitti.synthetic.generator import (
    DATE,
    FULL_SIZE,
    GT_MAX_DEPTH,
    LIDAR_ELEVATION_DEG,
    ODOMETRY_SEQUENCES,
    SETTINGS_FILE,
    TEST_DRIVE,
    TRAIN_DRIVE,
    Inconsistency,
    SyntheticKitti,
    build_parser,
    generate,
    main,
)
from examples.kitti.synthetic.generator import (
    _shading as _shading,  # private: the tests check the shading maps
)
from examples.kitti.synthetic.scene import CAR_MODES

__all__ = [
    "CAR_MODES",
    "DATE",
    "FULL_SIZE",
    "GT_MAX_DEPTH",
    "LIDAR_ELEVATION_DEG",
    "ODOMETRY_SEQUENCES",
    "SETTINGS_FILE",
    "TEST_DRIVE",
    "TRAIN_DRIVE",
    "Inconsistency",
    "SyntheticKitti",
    "build_parser",
    "generate",
    "main",
]
