"""Plot helpers shared by the notebooks, the evaluation scripts and the demo.

Each takes matplotlib axes (or a path) and data; none computes a result.
"""

from __future__ import annotations

import cv2
import matplotlib.pyplot as plt
import numpy as np


def plot_view_errors(ax, names, errors, threshold=None, title=None, dropped=()):
    """Bar chart of per-view mean reprojection errors (thesis Fig. 5.8).

    Parameters
    ----------
    ax : matplotlib Axes
    names : sequence of str
    errors : sequence of float
        Mean pixel distance per view.
    threshold : float, optional
        Drawn as a dashed line.
    dropped : sequence of str
        Views drawn in red (the ones the refinement removes).
    """
    errors = np.asarray(errors, float)
    colors = ["tab:red" if n in dropped else "tab:blue" for n in names]
    ax.bar(range(len(errors)), errors, color=colors)
    ax.set_xticks(range(len(errors)), [_short(n) for n in names], rotation=60, fontsize=8)
    ax.axhline(errors.mean(), color="tab:orange", lw=1, label=f"mean {errors.mean():.3f} px")
    if threshold:
        ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g} px")
    ax.set_ylabel("mean reprojection error (px)")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def plot_calibration_rounds(result, threshold=None, axes=None):
    """First and last round of an intrinsic calibration side by side (Fig. 5.8a, b)."""
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True, layout="constrained")
    first, last = result.rounds[0], result.rounds[-1]
    plot_view_errors(axes[0], first.names, first.per_view_errors, threshold,
                     f"all views: rms {first.rms:.3f} px", dropped=result.dropped)
    if result.dropped:
        second = f"after dropping {len(result.dropped)} view(s): rms {last.rms:.3f} px"
    else:
        second = f"nothing above the threshold, nothing dropped: rms {last.rms:.3f} px"
    plot_view_errors(axes[1], last.names, last.per_view_errors, threshold, second)
    return axes


def save_view_error_figure(result, path, threshold=None):
    """Write :func:`plot_calibration_rounds` to an image file (one panel if nothing was dropped)."""
    if len(result.rounds) == 1:
        fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
        first = result.rounds[0]
        plot_view_errors(ax, first.names, first.per_view_errors, threshold,
                         f"{result.camera.name}: rms {first.rms:.3f} px, no view above the threshold")
    else:
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True, layout="constrained")
        plot_calibration_rounds(result, threshold, axes)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def draw_corners(image, view, pattern_size=None):
    """Colour copy of an image with the detected board corners drawn, BGR uint8.

    ``pattern_size`` (columns, rows) draws OpenCV's connected checkerboard;
    otherwise each corner is a circle with its id.
    """
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    points = view.image_points.astype(np.float32)
    if pattern_size is not None and view.found:
        cv2.drawChessboardCorners(canvas, pattern_size, points.reshape(-1, 1, 2), True)
        cv2.circle(canvas, tuple(np.round(points[0]).astype(int)), 8, (0, 0, 255), 2)
        return canvas
    for point, idx in zip(points, view.ids, strict=True):
        center = tuple(np.round(point).astype(int))
        cv2.circle(canvas, center, 4, (0, 0, 255), 1)
        cv2.putText(canvas, str(idx), center, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 160, 0), 1)
    return canvas


def show_bgr(ax, image, title=None):
    """Show a BGR or grey uint8 image on matplotlib axes."""
    if image.ndim == 3:
        ax.imshow(image[..., ::-1])
    else:
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def _short(name: str) -> str:
    return name.rsplit(".", 1)[0]


def plot_subpix_window(ax, image, corner, half_window, other=None, span=None, title=None,
                       labels=("window centre", "other estimate")):
    """Crop around one corner with ``cv2.cornerSubPix``'s (2 * half_window + 1) px window drawn.

    Parameters
    ----------
    ax : matplotlib Axes
    image : ndarray (H, W) uint8
    corner : (2,) pixels
        The window's centre, drawn as '+'.
    half_window : int
    other : (2,) pixels, optional
        A second estimate of the same corner, drawn as 'x'.
    span : float, optional
        Half size of the crop, px (default three half windows).
    labels : (str, str)
        Legend entries of the centre and of the other estimate.
    """
    from matplotlib.patches import Rectangle

    x, y = corner
    span = span or 3 * half_window
    ax.imshow(image, cmap="gray", vmin=0, vmax=255)
    side = 2 * half_window + 1
    ax.add_patch(Rectangle((x - half_window - 0.5, y - half_window - 0.5), side, side,
                           fill=False, color="gold", lw=1.5, label=f"{side} px window"))
    if other is not None:
        ax.plot(*other, "x", color="red", ms=10, mew=2, label=labels[1])
    ax.plot(x, y, "+", color="lime", ms=12, mew=2, label=labels[0])
    ax.set_xlim(x - span, x + span)
    ax.set_ylim(y + span, y - span)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left")
    return ax


_PLANES = {"top": (0, 2, "x (mm)", "z (mm), out of the wall"),
           "side": (2, 1, "z (mm), out of the wall", "y (mm)"),
           "front": (0, 1, "x (mm)", "y (mm)")}


def plot_room(ax, cameras, layout, view="top", markers=None, colors=None):
    """The room seen from above (``"top"``), the side or the front, with the cameras'
    fields of view traced to the wall (thesis Fig. 4.3b).

    Parameters
    ----------
    ax : matplotlib Axes
    cameras : sequence of Camera
        With poses.
    layout : vreelab.sim.params.Layout
        The wall's extent.
    view : str
        ``"top"`` (x-z), ``"side"`` (z-y) or ``"front"`` (x-y).
    markers : ndarray (..., 3), optional
        Points (e.g. marker paths) drawn in the same projection.
    """
    from .camera import undistort_points

    i, j, xlabel, ylabel = _PLANES[view]
    (x0, x1), (y0, y1) = layout.wall_x_mm, layout.wall_y_mm
    wall = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]], float)
    ax.plot(wall[:, i], wall[:, j], color="saddlebrown", lw=3, label="wall")
    colors = colors or plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, cam in enumerate(cameras):
        color = colors[k % len(colors)]
        c = cam.center
        width, height = cam.image_size
        corners = np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], float)
        rays = np.column_stack([undistort_points(cam, corners), np.ones(4)]) @ cam.R
        # Where the image's corner rays meet the wall plane z = 0.
        hits = c + (-c[2] / rays[:, 2])[:, None] * rays
        for hit in hits:
            ax.plot([c[i], hit[i]], [c[j], hit[j]], color=color, lw=0.6, alpha=0.6)
        outline = np.vstack([hits, hits[:1]])
        ax.plot(outline[:, i], outline[:, j], color=color, lw=0.8, ls="--")
        ax.plot(c[i], c[j], "o", color=color, label=cam.name)
    if markers is not None:
        points = np.asarray(markers, float).reshape(-1, 3)
        ax.plot(points[:, i], points[:, j], ".", ms=1, color="k", alpha=0.4)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_ir_frames(images, names, axes=None, vmax=255):
    """A row of IR frames with their camera names."""
    if axes is None:
        _, axes = plt.subplots(1, len(images), figsize=(3 * len(images), 5), layout="constrained")
    for ax, image, name in zip(np.atleast_1d(axes), images, names, strict=True):
        ax.imshow(image, cmap="gray", vmin=0, vmax=vmax)
        ax.set_title(name, fontsize=9)
        ax.set_axis_off()
    return axes


def save_track_figure(truth, estimates, names, path):
    """Front view (x-y) of true marker paths (lines) and tracked positions (dots), to a file.

    Parameters
    ----------
    truth, estimates : ndarray of shape (T, M, 3)
        mm; NaN estimates are left out.
    names : sequence of M str
    """
    fig, ax = plt.subplots(figsize=(6, 6), layout="constrained")
    for k, name in enumerate(names):
        line, = ax.plot(truth[:, k, 0], truth[:, k, 1], lw=1, label=f"{name} (truth)")
        ax.plot(estimates[:, k, 0], estimates[:, k, 1], ".", ms=2, color=line.get_color())
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.legend(fontsize=7)
    ax.set_title("tracked markers (dots) on their true paths (lines)")
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --------------------------------------------------------------------- hand pose (thesis Fig. 5.23, 5.24)


def plot_ycbcr_channels(axes, window_bgr, title=None):
    """Thesis Fig. 5.23: the window and its Y, Cb and Cr channels (four axes)."""
    ycrcb = cv2.cvtColor(window_bgr, cv2.COLOR_BGR2YCrCb)  # OpenCV's order: Y, Cr, Cb
    axes[0].imshow(window_bgr[..., ::-1])
    axes[0].set_title(title or "window", fontsize=9)
    for ax, channel, name in zip(axes[1:], (0, 2, 1), ("Y", "Cb", "Cr"), strict=True):
        ax.imshow(ycrcb[..., channel], cmap="gray", vmin=0, vmax=255)
        ax.set_title(name, fontsize=9)
    for ax in axes:
        ax.set_axis_off()
    return axes


def plot_hand_features(axes, window_bgr, pose, title=None):
    """Thesis Fig. 5.24 on four axes: mask with palm centre, radius and arm direction;
    skeleton; its endpoints; the fingertips kept (above the palm centre)."""
    for ax in axes:
        ax.imshow(window_bgr[..., ::-1])
        ax.set_axis_off()
    axes[0].set_title(title or "palm", fontsize=9)
    axes[1].set_title("skeleton", fontsize=9)
    axes[2].set_title("endpoints", fontsize=9)
    axes[3].set_title("fingertips", fontsize=9)
    if not pose.found:
        axes[0].set_title(f"{title or ''} no hand", fontsize=9)
        return axes
    overlay = np.zeros((*pose.mask.shape, 4))
    overlay[pose.mask > 0] = (0.1, 0.9, 0.2, 0.45)
    axes[0].imshow(overlay)
    c, r = pose.palm_center, pose.palm_radius_px
    axes[0].add_patch(plt.Circle(c, r, fill=False, color="b", lw=1.5))
    axes[0].plot(*c, "b+", ms=10)
    axes[0].arrow(*c, *(1.5 * r * pose.arm_direction), color="y", width=0.5, head_width=4)
    ys, xs = np.nonzero(pose.skeleton)
    for ax in axes[1:3]:
        ax.imshow(pose.mask, cmap="gray", alpha=0.6)
        ax.plot(xs, ys, ",", color="r") if len(xs) > 2000 else ax.plot(xs, ys, ".", color="r", ms=1)
    if len(pose.endpoints):
        axes[2].plot(*pose.endpoints.T, "o", mfc="none", mec="y", ms=6)
    axes[3].add_patch(plt.Circle(c, r, fill=False, color="b", lw=1))
    if len(pose.fingertips):
        axes[3].plot(*pose.fingertips.T, "o", mfc="none", mec="m", ms=8, mew=2)
        for tip in pose.fingertips:
            axes[3].plot([c[0], tip[0]], [c[1], tip[1]], "m-", lw=0.8)
    axes[3].set_title(f"fingertips: {len(pose.fingertips)}, openness {pose.openness:.2f}", fontsize=9)
    return axes


def plot_opening_width(ax, t, truth, estimates, ylabel="opening width (px)"):
    """Opening width over time: the truth (line) and estimates (dots, NaN where no hand)."""
    ax.plot(t, truth, "k-", lw=1.5, label="truth")
    for name, values in estimates.items():
        ax.plot(t, values, ".", ms=4, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    return ax


def plot_skin_tone_study(axes, table, tones_srgb):
    """IoU and opening-width error per Monk Skin Tone, one line per method (two axes).

    ``table`` is a pandas DataFrame with columns ``tone``, ``method``, ``iou_median``,
    ``iou_p10``, ``width_error_px_median``.
    """
    for method, part in table.groupby("method", sort=False):
        axes[0].plot(part["tone"], part["iou_median"], "o-", label=f"{method} (median)")
        axes[0].plot(part["tone"], part["iou_p10"], "v:", color=axes[0].lines[-1].get_color(),
                     label=f"{method} (10th percentile)")
        axes[1].plot(part["tone"], part["width_error_px_median"], "o-", label=method)
    axes[0].set_ylabel("segmentation IoU")
    axes[0].set_ylim(0, 1.02)
    axes[1].set_ylabel("opening-width error (px, median)")
    for ax in axes:
        ax.set_xlabel("Monk Skin Tone")
        ax.set_xticks(range(1, len(tones_srgb) + 1))
        for k, rgb in enumerate(tones_srgb, start=1):
            ax.add_patch(plt.Rectangle((k - 0.4, -0.08), 0.8, 0.05, color=np.asarray(rgb) / 255,
                                       transform=ax.get_xaxis_transform(), clip_on=False))
        ax.legend(fontsize=7)
    return axes


# ---------------------------------------------------------------- orientation (thesis 6.2.3)
def plot_rest_deviation(ax, t, q, title=None):
    """A resting tracker's deviation per axis from its mean orientation, deg (thesis Fig. 6.8)."""
    from .inertial import rest_deviation

    deviation = np.degrees(rest_deviation(q))
    for axis, color in zip("xyz", ("tab:red", "tab:green", "tab:blue"), strict=True):
        ax.plot(t, deviation[:, "xyz".index(axis)], color=color, lw=0.8, label=axis)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("deviation (deg)")
    ax.legend(loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)


def plot_heading(ax, t, estimates: dict, truth=None, title=None):
    """Heading (deg, from north towards east) of sensor-to-ENU orientations (thesis Fig. 6.10)."""
    from .inertial import quat_rotate

    def heading(q):
        x = quat_rotate(q, [1.0, 0.0, 0.0])
        return np.degrees(np.unwrap(np.arctan2(x[:, 0], x[:, 1])))

    if truth is not None:
        ax.plot(t, heading(truth), color="black", lw=2.0, alpha=0.4, label="truth")
    for name, q in estimates.items():
        ax.plot(t, heading(q), lw=0.9, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("heading of the x axis (deg)")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)


def plot_orientation_error(ax, t, estimates: dict, truth, title=None):
    """Total orientation error against truth over time, deg."""
    from .inertial import orientation_errors

    for name, q in estimates.items():
        ax.plot(t, np.degrees(orientation_errors(q, truth)[0]), lw=0.9, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error (deg)")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)


def plot_mag_cloud(ax, raw, calibrated, field_ut=None, every=3):
    """Magnetometer samples before and after calibration on a 3-D axis (thesis Fig. 3.9)."""
    raw, calibrated = np.asarray(raw)[::every], np.asarray(calibrated)[::every]
    ax.scatter(*raw.T, s=2, color="tab:red", label="raw")
    ax.scatter(*calibrated.T, s=2, color="tab:blue", label="calibrated")
    if field_ut:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
        ax.plot_wireframe(field_ut * np.cos(u) * np.sin(v), field_ut * np.sin(u) * np.sin(v),
                          field_ut * np.cos(v), color="grey", lw=0.3)
    ax.set_xlabel("x (uT)")
    ax.set_ylabel("y (uT)")
    ax.set_zlabel("z (uT)")
    ax.legend(fontsize="small")
