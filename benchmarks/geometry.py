"""Throughput of the camera geometry (paper, "Performance Evaluations Using ADS-B-Equipped
Aircraft": five months of ADS-B fixes are projected into eight cameras).

Prints points/s for geodetic -> pixel (the ADS-B path) and pixel -> az/el, next to the floors they
are compared against: PROJ's geodetic -> ECEF alone, a plain numpy 3x3 rotation over the same
points, and ``cv2.projectPoints`` / ``cv2.undistortPoints`` on the same rays. Target: >= 1 M
points/s for geodetic -> pixel on a 2-core machine. Figures only; nothing is asserted. It also
prints each camera's FOV through its model and the array's sky coverage (elevation bands seen at
every / some / no azimuth; :func:`~dalek_assets.calibration.report.sky_coverage`).

    .venv/bin/python benchmarks/geometry.py [--points 1000000] [--repeat 3] [--camera 3]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from dalek_assets.calibration import site_cameras, site_frame, sky_coverage
from dalek_assets.calibration.geodesy import _to_ecef
from dalek_assets.site import load_site


def best_of(repeat: int, fn) -> float:
    """Fastest of ``repeat`` runs, seconds (the least disturbed by the rest of the machine)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def line(label: str, n: int, seconds: float, ref: tuple[str, float] | None = None) -> None:
    rate = n / seconds
    extra = f"   {seconds / ref[1]:5.2f} x {ref[0]}" if ref else ""
    print(f"  {label:<48s} {seconds * 1e3:8.1f} ms  {rate / 1e6:7.2f} M points/s{extra}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--camera", type=int, default=3)
    args = ap.parse_args()
    n = args.points

    site = load_site()
    cams = site_cameras(site)
    cam = cams[args.camera]
    rng = np.random.default_rng(0)
    # Airplanes within the paper's 10 km square around the site, 200-4000 m above the ellipsoid.
    lat = site.latitude_deg + rng.uniform(-0.045, 0.045, n)
    lon = site.longitude_deg + rng.uniform(-0.061, 0.061, n)
    h = rng.uniform(200.0, 4000.0, n)

    print(f"{n:,} points, camera {cam.id}, best of {args.repeat}")
    print("floors:")
    tr = _to_ecef()
    t_proj = best_of(args.repeat, lambda: tr.transform(lon, lat, h))
    line("pyproj EPSG:4979 -> EPSG:4978 alone", n, t_proj)
    x, y, z = tr.transform(lon, lat, h)
    M = cam.R @ cam.frame.ecef_to_enu

    def rotate_soa():
        return (
            M[0, 0] * x + M[0, 1] * y + M[0, 2] * z,
            M[1, 0] * x + M[1, 1] * y + M[1, 2] * z,
            M[2, 0] * x + M[2, 1] * y + M[2, 2] * z,
        )

    t_rot = best_of(args.repeat, rotate_soa)
    line("numpy 3x3 rotation, component arrays", n, t_rot)
    pts = np.stack([x, y, z], axis=-1)
    line("numpy (N,3) @ (3,3)", n, best_of(args.repeat, lambda: pts @ M.T))
    cam_pts = np.stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n), np.ones(n)], axis=-1)
    zero = np.zeros(3)
    t_cv = best_of(args.repeat, lambda: cv2.projectPoints(cam_pts, zero, zero, cam.K, cam.dist))
    line("cv2.projectPoints alone (camera-frame points)", n, t_cv)
    floor = t_proj + t_rot
    line("floor = pyproj + 3x3 rotation", n, floor)

    print("camera model:")
    t_geo = best_of(args.repeat, lambda: cam.geodetic_to_pixel(lat, lon, h))
    line("geodetic_to_pixel", n, t_geo, ("floor", floor))
    line(
        "ray_to_pixel (same camera-frame points)",
        n,
        best_of(args.repeat, lambda: cam.ray_to_pixel(cam_pts)),
        ("cv2.projectPoints", t_cv),
    )
    u, v, _ = cam.geodetic_to_pixel(lat, lon, h)
    t_all = best_of(1, lambda: [c.geodetic_to_pixel(lat, lon, h) for c in cams.values()])
    line("geodetic_to_pixel x 8 cameras (point-cameras)", 8 * n, t_all)

    def enu_once():
        enu = site_frame(site).geodetic_to_enu(lat, lon, h)
        return [c.enu_to_pixel(enu) for c in cams.values()]

    line("geodetic_to_enu once + enu_to_pixel x 8", 8 * n, best_of(1, enu_once))

    uu = rng.uniform(-0.5, cam.width - 0.5, n)
    vv = rng.uniform(-0.5, cam.height - 0.5, n)
    t_pix = best_of(args.repeat, lambda: cam.pixel_to_azel(uu, vv))
    line("pixel_to_azel", n, t_pix)
    az, el = cam.pixel_to_azel(uu, vv)
    line("azel_to_pixel", n, best_of(args.repeat, lambda: cam.azel_to_pixel(az, el)))
    src = np.stack([uu, vv], axis=-1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)
    t_und = best_of(args.repeat, lambda: cv2.undistortPoints(src, cam.K, cam.dist, criteria=crit))
    line("cv2.undistortPoints, 20 it / 1e-9 (reference)", n, t_und)

    u2, v2, _ = cam.azel_to_pixel(az, el)
    print(f"pixel -> az/el -> pixel max error: {np.nanmax(np.hypot(u2 - uu, v2 - vv)):.2e} px")
    print(f"points in camera {cam.id}'s field of view: {cam.in_fov(u, v).mean():.1%}")
    print(f"geodetic_to_pixel: {n / t_geo / 1e6:.2f} M points/s (target >= 1 M points/s)")

    print("field of view through the model (H x V, deg; fx = fy):")
    for c in cams.values():
        h_fov, v_fov = c.measured_fov_deg()
        print(f"  camera {c.id}: f = {c.K[0, 0]:.2f} px, {h_fov:.3f} x {v_fov:.3f}")
    cov = sky_coverage(list(cams.values()))
    for key in ("fov", "sky"):
        bands = ", ".join(f"{r['el_deg'][0]:g}-{r['el_deg'][1]:g} {r['coverage']}"
                          for r in cov[key])
        print(f"sky coverage ({key}, elevation deg): {bands}")


if __name__ == "__main__":
    main()
