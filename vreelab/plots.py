"""Plot helpers shared by the notebooks, the evaluation scripts and the demo.

Each takes matplotlib axes (or a path) and data; none computes a result.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np

from .thesis import THESIS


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


def save_figure(fig, path, dpi: int = 100) -> None:
    """Write a figure to an image file whole or not at all (the format from the file's suffix), then
    close it."""
    from .outputs import open_output

    try:
        with open_output(path, "wb", what="picture") as handle:
            fig.savefig(handle, format=Path(path).suffix.lstrip(".").lower() or "png", dpi=dpi)
    finally:
        plt.close(fig)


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
    save_figure(fig, path, dpi=100)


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


def show_board_views(axes, images, views, titles, pattern_size=None):
    """Each image with its detected board corners (:func:`draw_corners`), one per axes."""
    for ax, image, view, title in zip(axes, images, views, titles, strict=True):
        show_bgr(ax, draw_corners(image, view, pattern_size), title)
    return axes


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
    save_figure(fig, path, dpi=100)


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


def plot_ycbcr_windows(axes, windows, titles):
    """:func:`plot_ycbcr_channels` of each window on one row of ``axes`` (R, 4)."""
    for row, window, title in zip(axes, windows, titles, strict=True):
        plot_ycbcr_channels(row, window, title=title)
    return axes


def plot_hand_poses(axes, windows, poses, titles):
    """:func:`plot_hand_features` of each window and its pose on one row of ``axes`` (R, 4)."""
    for row, window, pose, title in zip(axes, windows, poses, titles, strict=True):
        plot_hand_features(row, window, pose, title=title)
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



def plot_latency_over_time(ax, sessions: dict, thesis_s=None, at_s: float = 60.0, title=None, colors=None,
                           max_points: int = 3000):
    """Latency of each result against the time it was delivered, one series per design (log scale).

    ``sessions`` maps a label to a table with ``result_s`` and ``latency_s`` (s): measured results are
    drawn as dots (1 in k of more than ``max_points``, the legend says so), a label ending in
    ``"(model)"`` as a line; ``colors`` maps labels to colours.
    ``thesis_s`` marks the thesis' figure (above ``thesis_s`` after ``at_s``) as a triangle.
    """
    colors = colors or {}
    for label, table in sessions.items():
        if label.endswith("(model)"):
            ax.plot(table["result_s"], table["latency_s"], "-", lw=0.8, alpha=0.5, label=label, zorder=2,
                    color=colors.get(label))
        else:
            # Ten minutes at 30 fps are 18,000 results: every k-th keeps the picture small.
            every = max(1, len(table) // max_points)
            shown = table.iloc[::every]
            ax.plot(shown["result_s"], shown["latency_s"], ".", ms=3, alpha=0.7, zorder=3,
                    color=colors.get(label), label=label if every == 1 else f"{label}, 1 in {every} shown")
    if thesis_s is not None:
        ax.plot([at_s], [thesis_s], "k^", ms=8, label=f"thesis: above {thesis_s:g} s after {at_s:g} s")
    ax.set_yscale("log")
    ax.set_xlabel("time the result is delivered (s)")
    ax.set_ylabel("latency: result - capture (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def plot_backend_tones(axes, table, tones_srgb):
    """Per Monk Skin Tone and method: median opening-width error, the share of open-hand frames with
    three fingertips or more, and openness AUC (three axes; ``table`` as
    :func:`vreelab.experiments.hand.skin_tone_study` returns it)."""
    columns = (("width_error_px_median", "opening-width error (px, median)"),
               ("open_with_3_tips", "open hand: share with >= 3 fingertips"),
               ("auc", "openness AUC, open against closed"))
    for method, part in table.groupby("method", sort=False):
        for ax, (column, _) in zip(axes, columns, strict=True):
            ax.plot(part["tone"], part[column], "o-", label=method)
    for ax, (_, label) in zip(axes, columns, strict=True):
        ax.set_ylabel(label)
        ax.set_xlabel("Monk Skin Tone")
        ax.set_xticks(range(1, len(tones_srgb) + 1))
        for k, rgb in enumerate(tones_srgb, start=1):  # the tones' swatches inside the axis' foot
            ax.add_patch(plt.Rectangle((k - 0.4, 0.0), 0.8, 0.04, color=np.asarray(rgb) / 255,
                                       transform=ax.get_xaxis_transform()))
        ax.legend(fontsize=7, loc="center right")
    axes[0].set_ylim(-0.08 * axes[0].get_ylim()[1], None)
    axes[1].set_ylim(-0.06, 1.04)
    axes[2].set_ylim(min(0.45, axes[2].get_ylim()[0]), 1.02)
    return axes


def plot_latency_panels(axes, series: dict, cost_ms: dict, thesis_s=None, at_s: float = 60.0,
                        fps: float = 30.0):
    """:func:`plot_latency_over_time` of each backend on its own axis (``series`` and ``cost_ms`` as
    :func:`vreelab.experiments.hand.latency_study` returns them)."""
    for ax, (backend, sessions) in zip(axes, series.items(), strict=True):
        # One colour per design, its measurement and its model alike.
        colors = {label: "C0" if label.startswith("newest") else "C3" for label in sessions}
        plot_latency_over_time(ax, sessions, thesis_s=thesis_s, at_s=at_s, colors=colors,
                               title=f"{backend}: {fps:g} fps frames, median cost {cost_ms[backend]:.0f} ms "
                                     "per frame (this machine)")
    return axes

# ---------------------------------------------------------------- orientation (thesis 6.2.3)
def plot_rest_deviation(ax, t, q, title=None):
    """A resting tracker's deviation per axis from its mean orientation, deg (thesis Fig. 6.8)."""
    from .metrics import rest_deviation

    deviation = np.degrees(rest_deviation(q))
    for axis, color in zip("xyz", ("tab:red", "tab:green", "tab:blue"), strict=True):
        ax.plot(t, deviation[:, "xyz".index(axis)], color=color, lw=0.8, label=axis)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("deviation (deg)")
    ax.legend(loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)


def plot_rest_deviations(axes, t, estimates: dict, titles):
    """:func:`plot_rest_deviation` of each estimate (name -> (N, 4) quaternions) on its own axes."""
    for ax, q, title in zip(axes, estimates.values(), titles, strict=True):
        plot_rest_deviation(ax, t, q, title)
    return axes


def plot_heading(ax, t, estimates: dict, truth=None, title=None):
    """Heading (deg, from north towards east, wrapped to (-180, 180]) of sensor-to-ENU
    orientations (thesis Fig. 6.10); the line stops at each wrap instead of crossing the axes."""
    from .experiments.orientation import break_at_wraps, heading_deg

    if truth is not None:
        ax.plot(*break_at_wraps(t, heading_deg(truth)), color="black", lw=2.0, alpha=0.4, label="truth")
    for name, q in estimates.items():
        ax.plot(*break_at_wraps(t, heading_deg(q)), lw=0.9, label=name)
    ax.set_ylim(-180.0, 180.0)
    ax.set_yticks(np.arange(-180.0, 181.0, 90.0))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("heading of the x axis (deg)")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)


def plot_orientation_error(ax, t, estimates: dict, truth, title=None):
    """Total orientation error against truth over time, deg."""
    from .metrics import orientation_errors

    for name, q in estimates.items():
        ax.plot(t, np.degrees(orientation_errors(q, truth)[0]), lw=0.9, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error (deg)")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)


def plot_mag_cloud(ax, raw, calibrated=None, field_ut=None, every=3, title=None):
    """Magnetometer samples before and, if ``calibrated`` is given, after calibration on a 3-D
    axis (thesis Fig. 3.9). A refused fit has no calibrated cloud: pass None and say why in
    ``title``."""
    raw = np.asarray(raw)[::every]
    ax.scatter(*raw.T, s=2, color="tab:red", label="raw")
    if calibrated is not None:
        ax.scatter(*np.asarray(calibrated)[::every].T, s=2, color="tab:blue", label="calibrated")
    if field_ut:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
        ax.plot_wireframe(field_ut * np.cos(u) * np.sin(v), field_ut * np.sin(u) * np.sin(v),
                          field_ut * np.cos(v), color="grey", lw=0.3)
    ax.set_xlabel("x (uT)")
    ax.set_ylabel("y (uT)")
    ax.set_zlabel("z (uT)")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title, fontsize="small")


def plot_rest_grid(axes, runs: dict, bias: str, settle_s: float, methods=("mahony", "complementary"),
                   names=None):
    """The resting tracker's deviation per noise scale (rows) and method (columns) on one shared
    y scale, symmetric about 0 (thesis Fig. 6.8 at half, nominal and double noise).

    Parameters
    ----------
    axes : ndarray of shape (S, M) of matplotlib axes (S scales, M methods)
    runs : dict of (bias label, noise scale) -> result of
        :func:`vreelab.experiments.orientation.orientation_on_scene` (:func:`resting_study`'s)
    bias : the bias label shown
    """
    from .metrics import rest_deviation

    names = names or {m: m for m in methods}
    largest = 0.0
    shown = [(scale, run) for (label, scale), run in runs.items() if label == bias]
    for row, (scale, run) in zip(np.atleast_2d(axes), shown, strict=True):
        keep = run["t"] >= settle_s
        for ax, method in zip(row, methods, strict=True):
            q = run[method][keep]
            largest = max(largest, float(np.abs(np.degrees(rest_deviation(q))).max()))
            plot_rest_deviation(ax, run["t"][keep], q, f"{names[method]}, noise x {scale:g}")
    for ax in np.ravel(axes):
        ax.set_ylim(-1.05 * largest, 1.05 * largest)
    return axes


def plot_rotating_disturbance(axes, run: dict, disturbance, names: dict, window=None):
    """Error against truth (left) and the wrapped heading (right) of a rotating tracker with
    its magnetic disturbance shaded (thesis Fig. 6.10), on a shared time axis.

    Parameters
    ----------
    axes : two matplotlib axes
    run : result of :func:`vreelab.experiments.orientation.orientation_on_scene`
    disturbance : vreelab.sim.imu.MagneticDisturbance
    names : method -> label, the estimates shown
    window : (start, stop) s of the heading panel, or None (all)
    """
    t = run["t"]
    estimates = {label: run[method] for method, label in names.items()}
    plot_orientation_error(axes[0], t, estimates, run["truth"], "error against truth")
    keep = np.ones(len(t), bool) if window is None else (t >= window[0]) & (t <= window[1])
    plot_heading(axes[1], t[keep], {k: v[keep] for k, v in estimates.items()}, run["truth"][keep],
                 "heading while rotating (disturbance shaded)")
    shaded = (disturbance.start_s, disturbance.start_s + disturbance.duration_s)
    for ax in axes:
        ax.axvspan(*shaded, color="orange", alpha=0.15)
    if window is not None:
        for ax in axes:
            ax.set_xlim(*window)
    return axes


def plot_broad_errors(ax, table, methods=("complementary", "mahony", "vqf")):
    """BROAD's total error (RMS over the moving samples, deg) per trial and method, grouped bars."""
    trials = list(dict.fromkeys(table["trial"]))
    width = 0.8 / len(methods)
    x = np.arange(len(trials))
    for k, method in enumerate(methods):
        values = table[table["method"] == method].set_index("trial")["total_deg"].reindex(trials)
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, values, width, label=method)
    ax.set_xticks(x, [name[:2] if name != "mean" else name for name in trials])
    ax.set_xlabel("BROAD trial")
    ax.set_ylabel("total error (deg)")
    ax.legend(fontsize="small")
    return ax


# ---------------------------------------------------------------- the real IR frames' noise fit
def plot_spot_profile(ax, rho, values, radius_px, psf_sigma_px, level_dn, max_radius_px=12.0,
                      data_label="real pixels", model_label=None):
    """A spot's pixels against their distance from its centre, with the simulator's profile
    (:func:`vreelab.sim.markers.spot_profile`, clipped to 8 bits).

    Parameters
    ----------
    rho, values : array_like of shape (N,)
        Distance, px, and grey level, DN (:func:`vreelab.experiments.ir_noise.radial_profile`).
    radius_px, psf_sigma_px, level_dn : float
        The drawn profile's disc radius and PSF, px, and level, DN.
    """
    from .sim.markers import spot_profile

    ax.plot(rho, values, ".", ms=3, alpha=0.5, label=data_label)
    r = np.linspace(0, max_radius_px, 200)
    ax.plot(r, np.clip(spot_profile(r, radius_px, psf_sigma_px, level_dn), 0, 255), label=model_label)
    ax.set_xlabel("distance from the spot centre (px)")
    ax.set_ylabel("grey level (DN)")
    ax.legend(fontsize=8)
    return ax


def plot_level_fractions(ax, fractions: dict):
    """Bars of the fraction of pixels per grey level, side by side, log scale.

    ``fractions`` maps a label to the fractions at levels 0, 1, ...
    (:func:`vreelab.experiments.ir_noise.level_fractions`).
    """
    width = 0.8 / len(fractions)
    for k, (label, values) in enumerate(fractions.items()):
        levels = np.arange(len(values))
        ax.bar(levels + (k - (len(fractions) - 1) / 2) * width, values, width=width, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("grey level (DN)")
    ax.set_ylabel("fraction of pixels")
    ax.legend(fontsize=8)
    return ax


# ---------------------------------------------------------------- optical tracking (thesis 5.2.1, 6.1, 6.2)
def plot_masked_blobs(axes, cameras, frames: dict, masks: dict, blobs: dict, masked_dn=60):
    """One IR frame per camera with its masked pixels grey and its blobs circled.

    Parameters
    ----------
    axes : sequence of matplotlib Axes, one per camera
    cameras : sequence of Camera
    frames, masks, blobs : dict of camera name -> Frame, bool mask (True: used), Blobs
    masked_dn : int
        Grey level drawn for the masked pixels.
    """
    from .optical import apply_mask

    for ax, cam in zip(axes, cameras, strict=True):
        shown = apply_mask(frames[cam.name].image, masks[cam.name])
        shown[~masks[cam.name]] = masked_dn
        ax.imshow(shown, cmap="gray", vmin=0, vmax=255)
        xy = blobs[cam.name].xy
        ax.plot(xy[:, 0], xy[:, 1], "o", mfc="none", mec="lime", ms=12)
        ax.set_title(f"{cam.name}: {len(xy)} blobs (grey: masked)", fontsize=9)
        ax.set_axis_off()
    return axes


def plot_epipolar_lines(ax, image_b, camera_a, camera_b, xy_a, xy_b=None, points=None, depth_mm=3000.0):
    """Epipolar lines of camera a's blobs in camera b's image, with b's blobs (circles) and
    3-D points reprojected into b (crosses).

    Each line is traced in b's normalised coordinates and mapped back through b's
    distortion, so it bends as the image does.

    Parameters
    ----------
    ax : matplotlib Axes
    image_b : ndarray of shape (H, W), uint8
    camera_a, camera_b : Camera
        With poses.
    xy_a : array_like of shape (Na, 2), px
        Blobs of camera a.
    xy_b : array_like of shape (Nb, 2), px, optional
    points : array_like of shape (M, 3), mm, optional
    depth_mm : float
        Distance along b's rays at which the line's points are projected.
    """
    from .camera import project_points, undistort_points

    a, b = camera_a, camera_b
    ax.imshow(image_b, cmap="gray", vmin=0, vmax=255)
    R = b.R @ a.R.T
    t = b.t - R @ a.t
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    for xy in undistort_points(a, np.asarray(xy_a, float).reshape(-1, 2)):
        line = E @ np.append(xy, 1.0)  # in b's normalised coordinates: l . (x, y, 1) = 0
        xs = np.linspace(-0.6, 0.6, 200)
        ys = -(line[0] * xs + line[2]) / line[1]
        rays = np.column_stack([xs, ys, np.ones_like(xs)]) @ b.R  # in world directions
        uv = project_points(b, b.center + depth_mm * rays)
        ax.plot(uv[:, 0], uv[:, 1], lw=0.8)
    if xy_b is not None:
        xy_b = np.asarray(xy_b, float).reshape(-1, 2)
        ax.plot(xy_b[:, 0], xy_b[:, 1], "o", mfc="none", mec="lime", ms=10)
    if points is not None:
        reprojected = project_points(b, points)
        ax.plot(reprojected[:, 0], reprojected[:, 1], "x", color="red", ms=8)
    ax.set_xlim(0, b.image_size[0])
    ax.set_ylim(b.image_size[1], 0)
    ax.set_title(f"epipolar lines of {a.name}'s blobs in {b.name}", fontsize=9)
    return ax


def plot_resting_deviations(axes, runs: dict, rig: str = "left", bins=60, span_mm=None, labels=None):
    """Histograms of a resting marker's deviation from the truth per axis (thesis Fig. 6.3), one
    row per run, on shared bins: every panel of an axis (a column) has the same range and bin
    width, and every panel the same count scale.

    Parameters
    ----------
    axes : ndarray of shape (R, 3) of matplotlib Axes
    runs : dict of centroid name -> result of :func:`vreelab.experiments.resting_marker`
    rig : str
    bins : int
        Bins per axis.
    span_mm : float or array_like of shape (3,), optional
        The half-width each axis' range covers at least, mm; when given it is also drawn as a
        shaded band (e.g. the thesis' half-ranges, centred on the truth).
    labels : dict of centroid name -> str, optional
        Row titles (default: the names).

    Returns
    -------
    dict
        The :func:`vreelab.experiments.optical.shared_histograms` result drawn.
    """
    from matplotlib.ticker import MaxNLocator

    from .experiments.optical import resting_deviations, shared_histograms

    axes = np.asarray(axes).reshape(len(runs), 3)
    hist = shared_histograms({c: resting_deviations(run, rig) for c, run in runs.items()}, bins, span_mm)
    top = max(int(c.max()) for c in hist["counts"].values()) * 1.08 + 1
    labels = labels or {}
    for row, centroid in enumerate(runs):
        for k, axis in enumerate("xyz"):
            ax = axes[row, k]
            edges = hist["edges"][k]
            if span_mm is not None:
                band = float(np.broadcast_to(np.asarray(span_mm, float), (3,))[k])
                ax.axvspan(-band, band, color="0.9", zorder=0,
                           label="width of the thesis' ±" if row == k == 0 else None)
            ax.stairs(hist["counts"][centroid][k], edges, fill=True, color=f"C{row}")
            ax.axvline(0.0, color="k", lw=0.8, ls=":")
            ax.set_xlim(edges[0], edges[-1])
            ax.set_ylim(0, top)
            ax.xaxis.set_major_locator(MaxNLocator(nbins=5, symmetric=True))
            ax.tick_params(labelsize=8)
            ax.set_title(f"{labels.get(centroid, centroid)}, {axis} ({rig} rig)", fontsize=9)
            if row == len(runs) - 1:
                ax.set_xlabel(f"{axis} - truth (mm), bin {hist['width_mm'][k]:.3f} mm", fontsize=8)
            if k == 0:
                ax.set_ylabel("frame sets", fontsize=8)
    if span_mm is not None:
        axes[0, 0].legend(fontsize=7, loc="upper left")
    return hist


def plot_platform_paths(axes, results, runs=("thesis", "async")):
    """The measured positions of rotating-platform runs (thesis Fig. 6.5; after the settling
    time), one panel per scene and run so that no run hides another: seen from above for the
    horizontal platform (x, z), from the front for the vertical one (x, y). Each panel draws
    the true circle (black) and the least-squares fit of the points (dashed); the panels of one
    scene share their limits.

    Parameters
    ----------
    axes : ndarray of shape (S, len(runs)) of matplotlib Axes
    results : sequence of S results of :func:`vreelab.experiments.rotating_platform`
    runs : sequence of keys of :data:`vreelab.experiments.optical.PLATFORM_RUNS`
    """
    from .experiments.optical import PLATFORM_RUNS, fit_circle, measured_path

    axes = np.asarray(axes).reshape(len(results), len(runs))
    angle = np.linspace(0, 2 * np.pi, 361)
    for row, result in enumerate(results):
        circle = result["circle"]
        i, j = circle["axes"]
        centre, radius = circle["centre_mm"], circle["radius_mm"]
        half = 1.15 * radius
        for col, run in enumerate(runs):
            ax = axes[row, col]
            p = measured_path(result[run])
            fit = fit_circle(p)
            ax.plot(centre[i] + radius * np.cos(angle), centre[j] + radius * np.sin(angle), "k-", lw=0.8,
                    label="truth")
            ax.plot(p[:, i], p[:, j], ".", ms=2.5, color=f"C{col}", label=PLATFORM_RUNS[run][2])
            ax.plot(fit["centre_mm"][i] + fit["radius_mm"] * np.cos(angle),
                    fit["centre_mm"][j] + fit["radius_mm"] * np.sin(angle), "--", color="0.4", lw=0.8,
                    label=f"fit: r = {fit['radius_mm']:.1f} mm")
            ax.set_xlim(centre[i] - half, centre[i] + half)
            ax.set_ylim(centre[j] - half, centre[j] + half)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=8)
            ax.set_xlabel("x (mm)", fontsize=8)
            ax.set_ylabel("z (mm)" if j == 2 else "y (mm)", fontsize=8)
            ax.set_title(f"{result['scene']}: {PLATFORM_RUNS[run][2]}", fontsize=9)
            ax.legend(fontsize=7, loc="center")
    return axes


def plot_platform_unit_circles(axes, results, runs=("thesis", "async")):
    """Thesis Fig. 6.7 against the truth: each run's path scaled to radius 1 about the true
    centre (top row, the true circle is the unit circle) and its radial deviation from the true
    circle over the angle, mm (bottom row, shared scale). The run drawn first is drawn larger and
    lighter, so the later one stays visible on top of it.

    Parameters
    ----------
    axes : ndarray of shape (2, S) of matplotlib Axes
    results : sequence of S results of :func:`vreelab.experiments.rotating_platform`
    runs : sequence of keys of :data:`vreelab.experiments.optical.PLATFORM_RUNS`
    """
    from .experiments.optical import PLATFORM_RUNS, circle_residuals, measured_path, unit_circle_path

    axes = np.asarray(axes).reshape(2, len(results))
    angle = np.linspace(0, 2 * np.pi, 361)
    radial = {}
    for col, result in enumerate(results):
        circle = result["circle"]
        top, bottom = axes[0, col], axes[1, col]
        top.plot(np.cos(angle), np.sin(angle), "k-", lw=0.8, label="truth (radius 1)")
        for order, run in enumerate(runs):
            unit = unit_circle_path(result[run], circle)
            size, alpha = (4.0, 0.45) if order < len(runs) - 1 else (1.5, 0.9)
            top.plot(unit[:, 0], unit[:, 1], ".", ms=size, alpha=alpha, color=f"C{order}",
                     label=PLATFORM_RUNS[run][2])
            r = circle_residuals(measured_path(result[run]), circle["centre_mm"], circle["radius_mm"],
                                 circle["normal"])
            i, j = circle["axes"]
            p = measured_path(result[run]) - circle["centre_mm"]
            theta = np.degrees(np.arctan2(p[:, j], p[:, i]))
            radial[(col, run)] = (theta, r["radial_mm"], size, alpha, order)
        top.set_aspect("equal")
        top.set_xlim(-1.12, 1.12)
        top.set_ylim(-1.12, 1.12)
        top.tick_params(labelsize=8)
        top.set_title(f"{result['scene']}, scaled to radius 1", fontsize=9)
        top.legend(fontsize=7, loc="center")
        bottom.axhline(0.0, color="k", lw=0.8)
        bottom.set_xlim(-180, 180)
        bottom.set_xticks([-180, -90, 0, 90, 180])
        bottom.tick_params(labelsize=8)
        bottom.set_xlabel("angle on the circle (deg)", fontsize=8)
        bottom.set_ylabel("radial deviation from the true circle (mm)", fontsize=8)
    # One scale for every panel, set by the 99th percentiles (a single outlier would flatten the
    # rest); points beyond it are drawn on the edge and counted in the legend.
    limit = 1.3 * max(float(np.percentile(np.abs(r), 99)) for _, r, *_ in radial.values())
    for (col, run), (theta, r, size, alpha, order) in radial.items():
        beyond = int(np.sum(np.abs(r) > limit))
        label = PLATFORM_RUNS[run][2] + (f" ({beyond} beyond the scale, on its edge)" if beyond else "")
        axes[1, col].plot(theta, np.clip(r, -limit, limit), ".", ms=size, alpha=alpha, color=f"C{order}",
                          label=label)
    for ax in axes[1]:
        ax.set_ylim(-1.05 * limit, 1.05 * limit)
        ax.legend(fontsize=7, loc="lower right")
    return axes


def plot_subpixel_jitter(axes, run: dict, predicted_std_mm, rig: str = "left", bins: int = 40):
    """One resting run's deviation from the truth per axis on its own scale (sub-pixel jitter is
    too narrow to show on the rounded centroids' scale), with the normal density of the
    error-propagation prediction (:func:`vreelab.experiments.resting_error_propagation`)
    centred on the sample mean; the three panels share their range.

    Parameters
    ----------
    axes : sequence of 3 matplotlib Axes
    run : result of :func:`vreelab.experiments.resting_marker`
    predicted_std_mm : array_like of shape (3,)
        mm.
    rig : str
    bins : int
    """
    from matplotlib.ticker import MaxNLocator

    from .experiments.optical import resting_deviations

    deviations = resting_deviations(run, rig)
    centred = deviations - deviations.mean(axis=0)
    predicted = np.asarray(predicted_std_mm, float)
    half = 1.05 * max(float(np.abs(centred).max()), 4 * float(predicted.max()))
    edges = np.linspace(-half, half, bins + 1)
    x = np.linspace(-half, half, 200)
    for k, (ax, axis) in enumerate(zip(axes, "xyz", strict=True)):
        ax.hist(centred[:, k], edges, density=True, color="C1", alpha=0.8, label="measured")
        sigma = predicted[k]
        ax.plot(x, np.exp(-0.5 * (x / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi)), "k-", lw=1,
                label=f"predicted, std {sigma:.3f} mm")
        ax.set_xlim(-half, half)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, symmetric=True))
        ax.tick_params(labelsize=8)
        ax.set_xlabel(f"{axis} - mean (mm); mean - truth {deviations[:, k].mean():+.3f} mm", fontsize=8)
        ax.set_title(f"sub-pixel centroids, {axis} ({rig} rig)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel("density (1/mm)", fontsize=8)
    return axes


# ---------------------------------------------------------------- network (thesis 6.4.2)
#: Message types of the streams, in the order the network figures show them.
MESSAGE_KINDS = ("Pos", "Quat", "Hand", "Pose")


def plot_latency_histograms(axes, runs: dict, bins: dict):
    """Histograms of every datagram's latency, one row per run and one panel per message type.

    Parameters
    ----------
    axes : ndarray of shape (R, 4) of matplotlib Axes
    runs : dict of link name -> result of :func:`vreelab.experiments.run_streams`
    bins : dict of link name -> bin edges, ms (latencies above the last edge go in the last bin)
    """
    from .net import PORTS, STREAM_PORTS

    for row, (name, run) in enumerate(runs.items()):
        arrivals = run["arrivals"]
        latency_ms = (arrivals["arrival_us"] - arrivals["t_us"]) / 1000.0
        for ax, kind in zip(axes[row], MESSAGE_KINDS, strict=True):
            for stream in run["ports"]:
                if PORTS[STREAM_PORTS[stream]][1] != kind:
                    continue
                chosen = arrivals["stream"] == stream
                ax.hist(latency_ms[chosen].clip(upper=bins[name][-1]), bins=bins[name], histtype="step",
                        label=stream)
            ax.set_yscale("log")
            ax.set_title(f"{kind}, {name} link", fontsize=10)
            ax.set_xlabel("latency (ms)")
            ax.legend(fontsize=7)
        axes[row, 0].set_ylabel("datagrams")
    return axes


def plot_loss_over_time(axes, over_time: dict, total: dict, start_us: dict):
    """The receiver's cumulative lost count per stream (thin, coloured by message type) and of all
    streams together (thick), over the time since the link's start, one panel per link.

    Parameters
    ----------
    axes : sequence of matplotlib Axes, one per link
    over_time : dict of link name -> DataFrame of :func:`vreelab.experiments.loss_over_time`
    total : dict of link name -> DataFrame of :func:`vreelab.experiments.total_loss_over_time`
    start_us : dict of link name -> the time axis' origin, us
    """
    from .net import PORTS, STREAM_PORTS

    colours = dict(zip(MESSAGE_KINDS, ["C0", "C1", "C2", "C3"], strict=True))
    for ax, name in zip(axes, over_time, strict=True):
        start, labelled = start_us[name], set()
        for stream, group in over_time[name].groupby("stream", sort=False):
            kind = PORTS[STREAM_PORTS[stream]][1]
            ax.step((group["arrival_us"] - start) * 1e-6, group["lost"], where="post", color=colours[kind],
                    alpha=0.5, lw=1, label=None if kind in labelled else f"{kind} streams")
            labelled.add(kind)
        ax.step((total[name]["arrival_us"] - start) * 1e-6, total[name]["lost"], where="post", color="k",
                lw=2, label="all streams")
        ax.set_title(f"cumulative lost, {name} link", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.yaxis.get_major_locator().set_params(integer=True)
    return axes


# ---------------------------------------------------------------- the simulated wall
def plot_marker_crops(axes, wall, frames, truths, positions, half_px: int = 25):
    """Each camera's frame cropped around the first marker it sees, titled with the markers the
    body hides from it and those outside its image (``half_px`` from the border or beyond).

    Parameters
    ----------
    axes : sequence of matplotlib Axes, one per IR camera of ``wall``
    wall : vreelab.sources.simulator.SimulatedWall
    frames, truths : sequences of Frame and FrameTruth, one per IR camera, in ``wall.ir_cameras`` order
    positions : ndarray of shape (M, 3)
        The markers at the frames' time, mm.
    """
    from .camera import project_points

    names = wall.marker_names
    for ax, frame, truth, sim_camera in zip(axes, frames, truths, wall.ir_cameras, strict=True):
        uv = project_points(sim_camera.camera, positions)
        width, height = sim_camera.camera.image_size
        in_view = (uv[:, 0] > half_px) & (uv[:, 0] < width - half_px) \
            & (uv[:, 1] > half_px) & (uv[:, 1] < height - half_px)
        hidden = [n for n, vis in zip(names, truth.visible, strict=True) if not vis]
        outside = [n for n, ok in zip(names, in_view, strict=True) if not ok]
        shown = np.flatnonzero(truth.visible & in_view)
        ax.imshow(frame.image, cmap="gray", vmin=0, vmax=255)
        if len(shown):
            u, v = np.round(uv[shown[0]]).astype(int)
            ax.set_xlim(u - half_px, u + half_px)
            ax.set_ylim(v + half_px, v - half_px)
        label = names[shown[0]] if len(shown) else "no marker in view"
        ax.set_title(f"{label}; hidden: {', '.join(hidden) or 'none'}; "
                     f"outside: {', '.join(outside) or 'none'}", fontsize=7)
    return axes


def plot_marker_paths(ax, paths, names, title="marker paths, front view"):
    """Front view (x-y) of marker paths (T, M, 3) mm, one line per marker name."""
    for m, name in enumerate(names):
        ax.plot(paths[:, m, 0], paths[:, m, 1], lw=1, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def plot_marker_speeds(ax, times, velocities, names):
    """Speed of each marker over time: ``velocities`` (T, M, 3) mm/s at ``times`` (T,) s, in m/s."""
    for m, name in enumerate(names):
        ax.plot(times, np.linalg.norm(velocities[:, m], axis=1) / 1000, lw=0.8, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("speed (m/s)")
    ax.legend(fontsize=8)
    return ax


def plot_exposure_phases(ax, schedules: dict, frames: int = 6):
    """The exposure starts of each camera's first ``frames`` frames, one row per camera (ms).

    ``schedules`` maps a camera name to its :class:`vreelab.sim.timing.FrameSchedule`.
    """
    names = list(schedules)
    for row, name in enumerate(names):
        starts = schedules[name].exposure_start_s[:frames]
        ax.plot(starts * 1000, np.full(len(starts), row), "|", ms=20, label=name)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("exposure start of the first frames (ms)")
    return ax


def plot_delivery_intervals(ax, intervals: dict, bins=None):
    """Histograms of the intervals between delivered frames (log scale), one per host load.

    ``intervals`` is :func:`vreelab.experiments.delivery_intervals`' result; ``bins`` (ms)
    default to 1 ms from 20 to 89 ms.
    """
    bins = np.arange(20, 90, 1.0) if bins is None else bins
    for hosts, entry in intervals.items():
        ax.hist(entry["intervals_ms"], bins=bins, histtype="step",
                label=f"{hosts} webcams on the host ({entry['dropped_percent']:.1f} % dropped)")
    ax.set_xlabel("interval between delivered frames (ms)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    return ax



_RIG_COLORS = {"calibrated": "tab:red", "true": "tab:blue", "calibration only": "tab:orange",
               "noise prediction": "tab:green"}


def _strip_with_mean(ax, centre, width, values, color, label):
    """The finite ``values`` as a strip of points around ``centre``, their mean as a bar."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    if not len(values):
        return
    spread = np.linspace(-0.3, 0.3, len(values)) * width if len(values) > 1 else np.zeros(1)
    ax.scatter(centre + spread, values, s=10, color=color, alpha=0.6, label=label)
    ax.hlines(values.mean(), centre - 0.45 * width, centre + 0.45 * width, color=color, lw=2)


def plot_rig_disagreement(ax, table, thesis=None,
                          kinds=("calibrated", "true", "calibration only", "noise prediction"),
                          quantity="rig distance"):
    """Per-position figures of :func:`vreelab.experiments.accuracy.accuracy_study` per axis and 3-D.

    One column of points per axis (``x``, ``y``, ``z``, ``3-D``) and cameras kind, each point
    one resting position's mean absolute difference (mm, log scale), the mean over positions
    as a bar (the noise prediction has no 3-D column); ``thesis`` (dict axis -> mm) is drawn as
    a black tick per axis.
    """
    axes_names = ("x", "y", "z", "3-D")
    width = 0.8 / len(kinds)
    for j, kind in enumerate(kinds):
        part = table[(table["cameras"] == kind) & (table["quantity"] == quantity)]
        for i, axis in enumerate(axes_names):
            _strip_with_mean(ax, i + (j - (len(kinds) - 1) / 2) * width, width, part[f"{axis} (mm)"],
                             _RIG_COLORS.get(kind, "grey"), kind if i == 0 else None)
    if thesis:
        for i, axis in enumerate(axes_names):
            if axis in thesis:
                ax.hlines(thesis[axis], i - 0.45, i + 0.45, color="black", lw=1.5,
                          label="thesis (hardware)" if i == 0 else None)
    ax.set_xticks(range(len(axes_names)), [f"|d{a}|" if a != "3-D" else "3-D distance" for a in axes_names])
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(plt.FormatStrFormatter("%g"))
    ax.set_ylabel(f"{quantity}, mean over frames (mm)")
    ax.grid(axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right", ncol=2)
    return ax


def plot_rig_disagreement_errors(ax, table, kinds=("calibrated", "true")):
    """Each estimate's 3-D error against the truth per resting position (mm, log scale).

    Columns: the left rig, the right rig and all four cameras (any two), for each cameras kind
    of :func:`vreelab.experiments.accuracy.accuracy_study`'s table; the mean as a bar.
    """
    estimates = ("left", "right", "any two")
    width = 0.8 / len(kinds)
    for j, kind in enumerate(kinds):
        for i, estimate in enumerate(estimates):
            part = table[(table["cameras"] == kind) & (table["quantity"] == f"{estimate} error")]
            _strip_with_mean(ax, i + (j - (len(kinds) - 1) / 2) * width, width, part["3-D (mm)"],
                             _RIG_COLORS.get(kind, "grey"), f"{kind} cameras" if i == 0 else None)
    ax.set_xticks(range(len(estimates)), ["left rig", "right rig", "any two (4 cameras)"])
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(plt.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(plt.NullFormatter())
    ax.set_ylabel("3-D error against truth, mean over frames (mm)")
    ax.grid(axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    return ax


def save_rig_disagreement_figure(table, path, thesis=None, dpi: int = 90):
    """:func:`plot_rig_disagreement` beside :func:`plot_rig_disagreement_errors`, saved as a PNG."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [4, 3]})
    plot_rig_disagreement(left, table, thesis=thesis)
    left.set_title("distance between the two rigs' positions")
    plot_rig_disagreement_errors(right, table)
    right.set_title("error against the simulator's truth")
    fig.tight_layout()
    save_figure(fig, path, dpi=dpi)

# --------------------------------------------------------------- dead-zone maps (thesis 6.4.1, Fig. 6.12)
#: Colours of the dead-zone classes (none, left rig only, right rig only, both rigs): Okabe & Ito's
#: colour-blind-safe palette (2008) for the rigs, black for the dead zone as in Fig. 6.12.
DEAD_ZONE_COLORS = ("#000000", "#0072B2", "#E69F00", "#D9D9D9")
#: Titles of the dead-zone rules (``vreelab.experiments.deadzone.RULES``).
DEAD_ZONE_RULE_TITLES = {"thesis": "thesis rule (a rig = both of its cameras)",
                         "thesis-own-side": "thesis rule, own side only",
                         "any-two": "any two of the four cameras (vreelab)"}


def dead_zone_legend_handles(classes, own_side=True):
    """Legend patches of the four classes (and the hatched own-side dead zone)."""
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=c, edgecolor="0.4", label=name)
               for c, name in zip(DEAD_ZONE_COLORS, classes, strict=True)]
    if own_side:
        handles.append(Patch(facecolor="0.45", edgecolor="white", hatch="//",
                             label="dead for the thesis' own-side tracker"))
    return handles


def plot_dead_zone_map(ax, vmap, rule="thesis", width=None, title=None, own_side=None):
    """One dead-zone map (thesis Fig. 6.12): the plane in front of the torso coloured by who sees
    a marker there, the body's outline seen from behind, the shoulder width and the chest line.

    Parameters
    ----------
    ax : matplotlib Axes
    vmap : dict
        :func:`vreelab.experiments.deadzone.visibility_map`.
    rule : str
        Which rule's classes to show.
    width : mapping, optional
        The dead stretch on the chest line under ``rule``: ``left_mm``, ``right_mm`` (from the
        pelvis' x) and ``width_fraction``, as a row of
        :func:`vreelab.experiments.deadzone.dead_zone_study`'s table; drawn on the chest line.
    own_side : str, optional
        A second rule (``"thesis-own-side"``) whose dead samples are hatched over the map.
    """
    from matplotlib.colors import ListedColormap

    pose, x, y, step = vmap["pose"], vmap["x"], vmap["y"], vmap["step_mm"]
    px = float(pose["pelvis_xy"][0])
    extent = (x[0] - px - step / 2, x[-1] - px + step / 2, y[0] - step / 2, y[-1] + step / 2)
    ax.imshow(vmap["classes"][rule], origin="lower", extent=extent, interpolation="nearest",
              cmap=ListedColormap(DEAD_ZONE_COLORS), vmin=-0.5, vmax=3.5)
    gx = x - px
    if own_side is not None:
        ax.contourf(gx, y, vmap["dead"][own_side].astype(float), levels=[0.5, 1.5], colors="none",
                    hatches=["//"])
        for collection in ax.collections[-1:]:
            collection.set_edgecolor("white")
            collection.set_linewidth(0.0)
    ax.contour(gx, y, vmap["outline"].astype(float), levels=[0.5], colors="#CC79A7", linewidths=1.2)
    half = 0.5 * pose["shoulder_width_mm"]
    sy = pose["shoulder_y_mm"]
    ax.annotate("", xy=(-half, sy), xytext=(half, sy),
                arrowprops={"arrowstyle": "|-|", "color": "white", "lw": 1.2, "shrinkA": 0, "shrinkB": 0})
    ax.text(0, sy + 20, "shoulder width", color="white", ha="center", va="bottom", fontsize=6)
    chest = pose["chest_y_mm"]
    ax.axhline(chest, color="white", lw=0.6, ls=":")
    if width is not None and np.isfinite(width["left_mm"]):
        ax.plot([width["left_mm"], width["right_mm"]], [chest, chest], color="#CC79A7", lw=3,
                solid_capstyle="butt")
        ax.text(width["right_mm"] + 15, chest - 15, f"{width['width_fraction']:.2f}", color="white",
                fontsize=7, va="top")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x from the pelvis (mm)", fontsize=8)
    ax.set_ylabel("height y (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(title or DEAD_ZONE_RULE_TITLES.get(rule, rule), fontsize=8)
    return ax


def plot_dead_zone_maps(maps: dict, table=None, rules=("thesis", "any-two"),
                        classes=("none", "left rig only", "right rig only", "both rigs"),
                        own_side=None):
    """The dead-zone maps: one row per climber position, one column per rule (thesis Fig. 6.12).

    Parameters
    ----------
    maps : dict of str -> dict
        Position name -> :func:`vreelab.experiments.deadzone.visibility_map`.
    table : pandas.DataFrame, optional
        :func:`vreelab.experiments.deadzone.dead_zone_study`'s table: each map's dead width.
    rules : sequence of str
        The columns.
    classes : sequence of str
        The class names (``vreelab.experiments.deadzone.CLASSES``).
    own_side : str or None
        A rule (``"thesis-own-side"``) hatched over the first column.

    Returns
    -------
    matplotlib Figure
    """
    names = list(maps)
    fig, axes = plt.subplots(len(names), len(rules), figsize=(3.2 * len(rules), 2.6 * len(names) + 0.9),
                             squeeze=False, sharex=True, sharey="row", layout="constrained")
    for r, name in enumerate(names):
        vmap = maps[name]
        px, py = vmap["pose"]["pelvis_xy"]
        for c, rule in enumerate(rules):
            title = f"{name} (pelvis x {px:+.0f}, y {py:+.0f} mm)\n{DEAD_ZONE_RULE_TITLES.get(rule, rule)}"
            width = None
            if table is not None:
                width = table[(table["position"] == name) & (table["rule"] == rule)].iloc[0]
            plot_dead_zone_map(axes[r, c], vmap, rule, width, title, own_side=own_side if c == 0 else None)
    z = maps[names[0]]["plane_z_mm"]
    fig.suptitle(f"Simulated: who sees a hand marker on the plane {z:.0f} mm in front of the wall\n"
                 "(the climber's back to the cameras; outline: the body seen from behind; bar: the dead\n"
                 "width on the chest line, in shoulder widths)", fontsize=8)
    fig.legend(handles=dead_zone_legend_handles(classes, own_side is not None), loc="outside lower center",
               ncol=3, fontsize=7, frameon=False)
    return fig


def plot_dead_zone_widths(ax, table, thesis_fraction=None, rules=("thesis", "thesis-own-side", "any-two")):
    """Dead-zone width on the chest line per climber position and rule, in shoulder widths.

    Parameters
    ----------
    ax : matplotlib Axes
    table : pandas.DataFrame
        :func:`vreelab.experiments.deadzone.dead_zone_study`'s table.
    thesis_fraction : float, optional
        The thesis' value (centred climber), drawn as a line.
    """
    positions = list(dict.fromkeys(table["position"]))
    width = 0.8 / len(rules)
    colors = ("#000000", "#CC79A7", "#009E73")
    for k, rule in enumerate(rules):
        rows = table[table["rule"] == rule].set_index("position").loc[positions]
        ax.bar(np.arange(len(positions)) + (k - (len(rules) - 1) / 2) * width, rows["width_fraction"],
               width, color=colors[k % len(colors)], label=DEAD_ZONE_RULE_TITLES.get(rule, rule))
    if thesis_fraction is not None:
        ax.axhline(thesis_fraction, color="#D55E00", ls="--", lw=1.2, label="thesis, centred (about 1/3)")
    ax.set_xticks(np.arange(len(positions)), positions)
    top = max(float(table["width_fraction"].max()), thesis_fraction or 0.0)
    ax.set_ylim(0.0, 1.5 * top)
    ax.set_ylabel("dead-zone width / shoulder width")
    ax.set_title("dead-zone width on the chest line (simulated)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    return ax


def plot_dead_zone_depth(ax, sweep, thesis_fraction=None, plane_z_mm=None):
    """Dead-zone width against the plane's depth: ray casting per rule and the analytic prism model.

    Parameters
    ----------
    ax : matplotlib Axes
    sweep : pandas.DataFrame
        :func:`vreelab.experiments.deadzone.depth_sweep`.
    thesis_fraction : float, optional
    plane_z_mm : float, optional
        The maps' plane, marked.
    """
    shoulder = sweep["shoulder_width_mm"]
    ax.plot(sweep["plane_z_mm"], sweep["prism_width_mm"] / shoulder, color="#D9D9D9", lw=5,
            label="analytic: torso as a vertical prism")
    styles = (("width_mm_thesis", "#000000", "o-"), ("width_mm_any-two", "#009E73", "x--"))
    for column, color, style in styles:
        ax.plot(sweep["plane_z_mm"], sweep[column] / shoulder, style, color=color, ms=4, lw=1,
                label="ray casting, " + DEAD_ZONE_RULE_TITLES[column.removeprefix("width_mm_")])
    if thesis_fraction is not None:
        ax.axhline(thesis_fraction, color="#D55E00", ls="--", lw=1.2, label="thesis, centred (about 1/3)")
    if plane_z_mm is not None:
        ax.axvline(plane_z_mm, color="0.5", lw=0.8, ls=":", label="the maps' plane")
    ax.set_xlabel("plane's distance from the wall (mm); chest surface at the right end")
    ax.set_ylabel("dead-zone width / shoulder width")
    ax.set_title("centred climber: width against the hand's depth (simulated)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    return ax


# --------------------------------------------------------------------- the live loop (thesis 6.3)

#: The thesis' figures a live run is shown against (6.3.1 rates, 6.3.2 latency per frame set).
THESIS_LIVE = {"pos": THESIS["position_rate"].value, "quat": THESIS["orientation_rate"].value,
               "latency_ms": THESIS["frame_latency"].value}


def plot_located_front_view(ax, truth, located: dict, cameras, wall=None):
    """Located markers against the truth seen from the front (world x, y), with the camera centres.

    Parameters
    ----------
    truth : ndarray of shape (N, 3), mm
    located : dict of str -> DataFrame with columns ``x``, ``y`` (mm)
        Per method, its located points.
    cameras : sequence of Camera
    wall : (x0, y0, width, height), mm, optional
        The wall's outline.
    """
    if wall is not None:
        ax.add_patch(plt.Rectangle(wall[:2], wall[2], wall[3], fill=False, color="0.5"))
    truth = np.asarray(truth, float)
    ax.scatter(truth[:, 0], truth[:, 1], s=120, facecolors="none", edgecolors="k", label="truth")
    for (method, points), marker in zip(located.items(), ("+", "x", "1", "2"), strict=False):
        ax.scatter(points["x"], points["y"], marker=marker, s=60, label=method)
    centers = np.array([c.center for c in cameras])
    ax.scatter(centers[:, 0], centers[:, 1], marker="s", color="tab:red", label="cameras (x, y)")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal")
    ax.legend(loc="upper right", fontsize=8)


def plot_live_session(fig, cameras, layout, details, summary):
    """A live run on one figure (3 x 3 panels): the room with the cameras and the climber's marker paths
    against truth (front and top views), position error over time, hand openness against truth,
    the trackers' orientation error, and per stream rate and latency beside the thesis'.

    Parameters
    ----------
    fig : matplotlib Figure
    cameras : sequence of Camera
        With poses (IR and RGB).
    layout : vreelab.sim.params.Layout
    details : dict
        From :func:`vreelab.live.track` with ``details=True``: ``log`` (stream -> messages),
        ``truth`` (the simulated climb) and ``truth_offset_s``.
    summary : dict
        The ``track`` object.
    """
    from .conventions import HANDS, LIMBS
    from .rotations import quat_multiply

    log, truth, offset = details["log"], details["truth"], details["truth_offset_s"]
    grid = fig.add_gridspec(3, 3)
    front = fig.add_subplot(grid[0:2, 0])
    top, height = fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    t0 = min(m.t_s for messages in log.values() for m in messages)
    paths = {}
    for limb in LIMBS:
        messages = log.get(f"pos/{limb}", [])
        t = np.array([m.t_s for m in messages])
        xyz = np.array([m.fields["xyz"] for m in messages]).reshape(-1, 3)
        paths[limb] = (t, xyz)
    times = np.arange(t0, max(t[-1] for t, _ in paths.values() if len(t)), 1 / 120.0)
    true_paths = truth.marker_positions(times - offset)
    plot_room(top, cameras, layout, view="top")
    for k, limb in enumerate(LIMBS):
        t, xyz = paths[limb]
        for ax, (i, j) in ((front, (0, 1)), (top, (0, 2))):
            ax.plot(true_paths[:, k, i], true_paths[:, k, j], color="k", lw=0.6)
            ax.plot(xyz[:, i], xyz[:, j], ".", ms=1.5, color=colours[k], label=limb if ax is front else None)
    (x0, x1), (y0, y1) = layout.wall_x_mm, layout.wall_y_mm
    front.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="saddlebrown", lw=2)
    # The climb, not the whole wall: the paths' extent and a margin.
    low, high = np.nanmin(true_paths, axis=(0, 1)), np.nanmax(true_paths, axis=(0, 1))
    front.set_xlim(low[0] - 250, high[0] + 250)
    front.set_ylim(low[1] - 250, high[1] + 250)
    front.set_aspect("equal")
    front.set_xlabel("x (mm)")
    front.set_ylabel("y (mm)")
    front.set_title("climber's markers (dots) on their true paths (black), front view", fontsize=9)
    front.legend(fontsize=7, markerscale=5)
    top.set_title("cameras and marker paths, top view", fontsize=9)
    top.legend(fontsize=6, loc="upper left", ncol=2)
    for k, limb in enumerate(LIMBS):
        t, xyz = paths[limb]
        height.plot(times - t0, true_paths[:, k, 1], color="k", lw=0.6)
        height.plot(t - t0, xyz[:, 1], ".", ms=1.5, color=colours[k])
    height.set_xlabel("t (s)")
    height.set_ylabel("y (mm)")
    height.set_title("marker heights over time (dots) against truth (black)", fontsize=9)
    error = fig.add_subplot(grid[0, 2])
    for k, limb in enumerate(LIMBS):
        t, xyz = paths[limb]
        if len(t):
            d = np.linalg.norm(xyz - truth.marker_positions(t - offset)[:, k], axis=1)
            error.plot(t - t0, d, lw=0.7, color=colours[k], label=limb)
    error.set_yscale("log")
    error.set_xlabel("t (s)")
    error.set_ylabel("position error (mm)")
    error.set_title("position error against truth", fontsize=9)
    hand = fig.add_subplot(grid[1, 2])
    for h, side in enumerate(HANDS):
        messages = [m for m in log.get(f"hand/{side}", []) if m.fields["confidence"] > 0]
        t = np.array([m.t_s for m in messages])
        hand.plot(times - t0, truth.hand_openness(times - offset)[:, h], lw=0.8, color=colours[2 * h])
        if len(t):
            hand.plot(t - t0, [m.fields["openness"] for m in messages], ".", ms=2, color=colours[2 * h],
                      label=f"{side} hand")
    hand.set_ylim(-0.05, 1.05)
    hand.set_xlabel("t (s)")
    hand.set_ylabel("openness")
    hand.set_title("hand openness (dots) against truth (lines)", fontsize=9)
    hand.legend(fontsize=7)
    orient = fig.add_subplot(grid[2, 0])
    for k, limb in enumerate(LIMBS):
        messages = log.get(f"quat/{limb}", [])
        if not messages:
            continue
        t = np.array([m.t_s for m in messages])
        q = np.array([m.fields["q"] for m in messages])
        true = truth.orientations(t - offset)[:, k] * np.array([1.0, -1.0, -1.0, -1.0])
        d = quat_multiply(true, q)
        angle = np.degrees(2 * np.arccos(np.clip(np.abs(d[:, 0]), 0, 1)))
        orient.plot(t - t0, angle, lw=0.7, color=colours[k], label=limb)
    orient.set_xlabel("t (s)")
    orient.set_ylabel("orientation error (deg)")
    orient.set_title("trackers' orientation against truth", fontsize=9)
    orient.legend(fontsize=7)
    rates = fig.add_subplot(grid[2, 1])
    latency = fig.add_subplot(grid[2, 2])
    names = list(summary["streams"])
    y = np.arange(len(names))
    rates.barh(y, [summary["streams"][n]["rate_hz"] for n in names], color="tab:blue")
    for kind, x in (("pos", THESIS_LIVE["pos"]), ("quat", THESIS_LIVE["quat"])):
        rows = [i for i, n in enumerate(names) if n.startswith(kind)]
        rates.vlines(x, min(rows) - 0.4, max(rows) + 0.4, color="k", ls="--")
    rates.set_yticks(y, names, fontsize=7)
    rates.invert_yaxis()
    rates.set_xlabel("rate (Hz); dashed: thesis 60 / 75 Hz")
    p50 = [summary["streams"][n]["latency_ms"]["p50"] or np.nan for n in names]
    p99 = [summary["streams"][n]["latency_ms"]["p99"] or np.nan for n in names]
    latency.barh(y - 0.2, p50, height=0.4, label="p50")
    latency.barh(y + 0.2, p99, height=0.4, label="p99")
    latency.axvline(THESIS_LIVE["latency_ms"], color="k", ls="--",
                    label=f"thesis {THESIS_LIVE['latency_ms']:g} ms")
    latency.set_yticks(y, [])
    latency.invert_yaxis()
    latency.set_xscale("log")
    latency.xaxis.set_minor_formatter(plt.NullFormatter())
    latency.set_xlabel("latency, capture to datagram (ms)")
    latency.legend(fontsize=7)
    return fig


def save_live_figure(cameras, layout, details, summary, path):
    """:func:`plot_live_session` to a file."""
    fig = plt.figure(figsize=(15, 11), layout="constrained")
    plot_live_session(fig, cameras, layout, details, summary)
    save_figure(fig, path, dpi=90)


def plot_stream_rates(ax, rates):
    """Per stream the update rate of each mode beside the thesis' and the design's (thesis 6.3.1).

    Parameters
    ----------
    ax : matplotlib Axes
    rates : pandas.DataFrame
        :func:`vreelab.experiments.live.rate_table` (``mode, stream, rate_hz, thesis_hz,
        design_hz``).
    """
    modes = list(dict.fromkeys(rates["mode"]))
    streams = list(dict.fromkeys(rates["stream"]))
    y = np.arange(len(streams))
    height = 0.8 / len(modes)
    for i, mode in enumerate(modes):
        part = rates[rates["mode"] == mode].set_index("stream").reindex(streams)
        ax.barh(y + (i - (len(modes) - 1) / 2) * height, part["rate_hz"], height=height, label=mode)
    first = rates.drop_duplicates("stream").set_index("stream").reindex(streams)
    for k, (thesis, design) in enumerate(zip(first["thesis_hz"], first["design_hz"], strict=True)):
        if np.isfinite(thesis):
            ax.vlines(thesis, k - 0.45, k + 0.45, color="k", ls="--", lw=1.2,
                      label="thesis (60 / 75 Hz)" if k == 0 else None)
        ax.vlines(design, k - 0.45, k + 0.45, color="tab:red", ls=":", lw=1.2,
                  label="design: 2 x fps, IMU rate, fps" if k == 0 else None)
    ax.set_yticks(y, streams, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("messages per second of the run (Hz)")
    ax.set_title("update rate per stream")
    ax.legend(fontsize=7, loc="lower right")


def plot_stage_times(ax, samples: dict, thesis: dict, period_ms: float, title: str | None = None):
    """Distributions of stage times on a log scale, with the thesis' figures and the frame period.

    Parameters
    ----------
    ax : matplotlib Axes
    samples : dict
        label -> (N,) times, ms (per call or per frame set).
    thesis : dict
        label -> the thesis' figure, ms, drawn on that row (missing: none).
    period_ms : float
        The camera frame period, ms (the budget of a frame set in real time).
    """
    labels = [k for k, v in samples.items() if len(v)]
    data = [np.maximum(np.asarray(samples[k], float), 1e-3) for k in labels]
    ax.boxplot(data, vert=False, whis=(5, 95), showfliers=False, medianprops={"color": "tab:blue"})
    marked = [(thesis[label], k) for k, label in enumerate(labels, start=1) if label in thesis]
    if marked:
        x, rows = zip(*marked, strict=True)
        ax.plot(x, rows, marker="D", color="k", ls="none", label="thesis (6.3.2)")
    ax.axvline(period_ms, color="tab:red", ls="--", lw=1, label=f"frame period {period_ms:.1f} ms")
    ax.set_yticks(range(1, len(labels) + 1), labels, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("ms (box: p25-p75, line: p50, whiskers: p5-p95)")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7, loc="lower right")


def plot_datagram_latency(ax, latencies: dict, bins=40, title=None):
    """Histograms of the latency from measurement to datagram per mode (one kind of stream).

    Parameters
    ----------
    ax : matplotlib Axes
    latencies : dict
        label -> (N,) latencies, ms.
    """
    values = [np.asarray(v, float) for v in latencies.values() if len(v)]
    if not values:
        return
    edges = np.linspace(0.0, max(float(np.max(v)) for v in values) * 1.02 + 1e-9, bins + 1)
    for label, v in latencies.items():
        if len(v):
            ax.hist(v, bins=edges, histtype="step", lw=1.5,
                    label=f"{label}: p50 {np.percentile(v, 50):.1f}, p95 {np.percentile(v, 95):.1f} ms")
    ax.set_xlabel("send time - measurement time (ms)")
    ax.set_ylabel("messages")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)


# ---------------------------------------------------------------- rig-placement planner (thesis 4.3.1, 6.4.1)
#: Colours of 0-4 cameras seeing a point: black where none does (as the dead zone), grey for one
#: (not triangulable), then Okabe & Ito's sky blue, blue and bluish green for two, three and four.
COVERAGE_COLORS = ("#000000", "#7F7F7F", "#56B4E9", "#0072B2", "#009E73")


def plot_coverage_map(ax, cmap: dict, what: str = "count", sigma_max=None, title=None, cameras=True):
    """One coverage map of the wall plane (:func:`vreelab.experiments.planner.coverage_map`), front view.

    Parameters
    ----------
    ax : matplotlib Axes
    cmap : dict
        :func:`~vreelab.experiments.planner.coverage_map`.
    what : {"count", "sigma"}
        The number of cameras that see each cell, or the 3-D RMS triangulation uncertainty (mm)
        where two or more do (blank elsewhere).
    sigma_max : float, optional
        Top of the uncertainty's colour scale, mm (share it between panels).
    cameras : bool
        Mark the cameras' x, y (they stand in front of the wall) and outline each one's view.

    Returns
    -------
    the image (for a colour bar)
    """
    from matplotlib.colors import ListedColormap

    if what not in ("count", "sigma"):
        raise ValueError(f"what: expected 'count' or 'sigma', got {what!r}")
    x, y = cmap["x"], cmap["y"]
    sx, sy = cmap["step_mm"]
    extent = (x[0] - sx / 2, x[-1] + sx / 2, y[0] - sy / 2, y[-1] + sy / 2)
    if what == "count":
        n = len(cmap["cameras"])
        image = ax.imshow(cmap["count"], origin="lower", extent=extent, interpolation="nearest",
                          cmap=ListedColormap(COVERAGE_COLORS[: n + 1]), vmin=-0.5, vmax=n + 0.5)
    else:
        image = ax.imshow(cmap["sigma_mm"], origin="lower", extent=extent, interpolation="nearest",
                          cmap="viridis", vmin=0.0, vmax=sigma_max)
        ax.set_facecolor("0.15")
    if cameras:
        styles = {"high": "-", "low": "--"}
        for k, camera in enumerate(cmap["cameras"]):
            color = "#E69F00" if camera.rig == "right" else "#CC79A7"
            ax.contour(x, y, cmap["views"][k].astype(float), levels=[0.5], colors=color, linewidths=0.8,
                       linestyles=styles.get(camera.name.rsplit("-", 1)[-1], "-"))
            cx, cy, _ = camera.center
            ax.plot(cx, cy, marker="^", color=color, mec="white", ms=6, clip_on=False)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)", fontsize=8)
    ax.set_ylabel("height y (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    if title:
        ax.set_title(title, fontsize=8)
    return image


def plot_coverage_maps(maps: dict, titles: dict | None = None):
    """The layouts' coverage maps side by side: one column per layout, rows camera count and
    triangulation uncertainty (a shared colour scale).

    Parameters
    ----------
    maps : dict of str -> dict
        Layout name -> :func:`vreelab.experiments.planner.coverage_map` (one depth).
    titles : dict of str -> str, optional
        Column titles; default the names with the share of the wall two cameras see.

    Returns
    -------
    matplotlib Figure
    """
    from matplotlib.patches import Patch

    names = list(maps)
    if not names:
        raise ValueError("maps: expected one or more coverage maps")
    sigma_max = max(float(np.nanmax(m["sigma_mm"])) if np.isfinite(m["sigma_mm"]).any() else 1.0
                    for m in maps.values())
    fig, axes = plt.subplots(2, len(names), figsize=(3.6 * len(names) + 0.6, 7.4), squeeze=False,
                             layout="constrained")
    for c, name in enumerate(names):
        m = maps[name]
        title = (titles or {}).get(name, f"{name}: {100 * m['share']:.1f} % of the wall by 2+ cameras")
        plot_coverage_map(axes[0, c], m, "count", title=title)
        image = plot_coverage_map(axes[1, c], m, "sigma", sigma_max,
                                  title=f"{name}: worst {m['worst_sigma_mm']:.2f} mm, "
                                        f"median {m['median_sigma_mm']:.2f} mm")
    fig.colorbar(image, ax=axes[1, :].tolist(), shrink=0.8,
                 label=f"3-D RMS triangulation error (mm), {maps[names[0]]['sigma_px']:g} px centroid noise")
    n = len(maps[names[0]]["cameras"])
    handles = [Patch(facecolor=COVERAGE_COLORS[k], edgecolor="0.4",
                     label=f"{k} camera{'s' if k != 1 else ''}") for k in range(n + 1)]
    handles += [plt.Line2D([], [], color="#CC79A7", label="left rig's views (high solid, low dashed)"),
                plt.Line2D([], [], color="#E69F00", label="right rig's views; triangles: the cameras")]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=7, frameon=False)
    z = maps[names[0]]["plane_z_mm"]
    fig.suptitle(f"Simulated cameras: how many see a marker {z:.0f} mm in front of the 3 m x 3 m wall "
                 f"(front view), and how well it triangulates", fontsize=9)
    return fig


def plot_layout_plans(ax, layouts) -> None:
    """Top view (x, z) of layouts: each rig's centre, its line of sight to the aim point on the wall.

    Parameters
    ----------
    ax : matplotlib Axes
    layouts : sequence of vreelab.experiments.planner.Layout
    """
    colors = ("#000000", "#009E73", "#D55E00", "#56B4E9")
    ax.axhline(0.0, color="0.5", lw=3)
    for k, layout in enumerate(layouts):
        color = colors[k % len(colors)]
        for side in ("left", "right"):
            rig = layout.rig(side)
            aim = rig.aim_mm
            ax.plot([rig.x_mm, aim[0]], [rig.z_mm, 0.0], color=color, lw=1, ls="--" if k else "-")
            ax.plot(rig.x_mm, rig.z_mm, "s", color=color, ms=7,
                    label=f"{layout.name}" if side == "left" else None)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("distance from the wall z (mm)")
    ax.set_aspect("equal")
    ax.set_ylim(-200, None)
    ax.set_title("top view: rigs and their lines of sight (wall in grey)", fontsize=9)
    ax.legend(fontsize=7, loc="upper center")


def plot_layout_dead_zones(dead: dict, position: str = "centred", rule: str = "thesis"):
    """The dead-zone maps (thesis Fig. 6.12) of several layouts side by side at one climber position.

    Parameters
    ----------
    dead : dict of str -> tuple
        Layout name -> :func:`vreelab.experiments.planner.dead_zone_widths`' (table, maps, lines).
    position, rule : str

    Returns
    -------
    matplotlib Figure
    """
    names = list(dead)
    if not names:
        raise ValueError("dead: expected one or more layouts' dead zones")
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.5), squeeze=False, sharey=True,
                             layout="constrained")
    for c, name in enumerate(names):
        table, maps, _ = dead[name]
        width = table[(table["position"] == position) & (table["rule"] == rule)].iloc[0]
        plot_dead_zone_map(axes[0, c], maps[position], rule, width,
                           f"{name}: {position}, {width['width_mm']:.0f} mm dead\n"
                           f"{DEAD_ZONE_RULE_TITLES.get(rule, rule)}")
    classes = ("none", "left rig only", "right rig only", "both rigs")
    fig.legend(handles=dead_zone_legend_handles(classes, False), loc="outside lower center", ncol=4,
               fontsize=7, frameon=False)
    return fig


# ------------------------------------------------------------- wand calibration (issue: operator calibration)
def plot_residual_map(ax, rmap: dict, vmax=None, title=None, arrows: bool = True):
    """One camera's residual map over its image (:func:`vreelab.experiments.wand.residual_map`).

    Colour: the median residual length per cell, px (blank where no LED was seen); arrows: the
    median residual vector per cell, all scaled alike so the longest reaches about a cell.

    Parameters
    ----------
    ax : matplotlib Axes
    rmap : dict
        :func:`~vreelab.experiments.wand.residual_map`.
    vmax : float, optional
        Top of the colour scale, px (share it between panels of one row).
    title : str, optional
    arrows : bool
        Draw the median vectors.

    Returns
    -------
    matplotlib QuadMesh (for a colour bar)
    """
    x_edges, y_edges = rmap["x_edges"], rmap["y_edges"]
    mesh = ax.pcolormesh(x_edges, y_edges, np.ma.masked_invalid(rmap["median_px"]), cmap="viridis",
                         vmin=0.0, vmax=vmax)
    if arrows:
        vector = rmap["vector_px"]
        longest = np.nanmax(np.linalg.norm(vector, axis=2)) if np.isfinite(vector).any() else np.nan
        if np.isfinite(longest) and longest > 0:
            xc, yc = 0.5 * (x_edges[:-1] + x_edges[1:]), 0.5 * (y_edges[:-1] + y_edges[1:])
            scale = 0.9 * rmap["cell_px"] / longest
            gx, gy = np.meshgrid(xc, yc)
            ax.quiver(gx, gy, scale * vector[..., 0], scale * vector[..., 1], color="white", angles="xy",
                      scale_units="xy", scale=1.0, width=0.006)
    width, height = rmap["image_size"]
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)  # image rows down
    ax.set_aspect("equal")
    ax.set_xticks([0, width])
    ax.set_yticks([0, height])
    ax.tick_params(labelsize=7)
    if title:
        ax.set_title(title, fontsize=8)
    return mesh


def plot_residual_maps(maps: dict):
    """Every camera's residual maps before (top row) and after (bottom row) the wand calibration.

    Parameters
    ----------
    maps : dict of str -> dict
        Camera name -> :func:`vreelab.experiments.wand.camera_residual_maps`' dict (``before``,
        ``after``).

    Returns
    -------
    matplotlib Figure
    """
    names = list(maps)
    if not names:
        raise ValueError("maps: expected one or more cameras' residual maps")
    fig, axes = plt.subplots(2, len(names), figsize=(2.3 * len(names) + 1.2, 7.6), squeeze=False,
                             layout="constrained")
    for r, (when, label) in enumerate((("before", "starting cameras"), ("after", "wand-calibrated"))):
        top = max(np.nanmax(np.append(maps[n][when]["median_px"].ravel(), 0.0)) for n in names) or None
        mesh = None
        for c, name in enumerate(names):
            rmap = maps[name][when]
            mesh = plot_residual_map(axes[r, c], rmap, vmax=top,
                                     title=f"{name}, {label}\nmedian {rmap['overall_median_px']:.3g} px")
        fig.colorbar(mesh, ax=axes[r, :].tolist(), shrink=0.8, label=f"median residual, {label} (px)")
    return fig


def plot_wand_length_map(ax, vmap: dict, vmax=None, title=None):
    """One map of the median wand-length error over two world axes
    (:func:`vreelab.experiments.wand.volume_map`); the number of poses in each cell printed in it.

    Returns
    -------
    matplotlib QuadMesh
    """
    edges = vmap["edges"]
    mesh = ax.pcolormesh(edges[0], edges[1], np.ma.masked_invalid(vmap["median"]), cmap="magma", vmin=0.0,
                         vmax=vmax)
    centres = [0.5 * (e[:-1] + e[1:]) for e in edges]
    for i, y in enumerate(centres[1]):
        for j, x in enumerate(centres[0]):
            if vmap["count"][i, j]:
                ax.text(x, y, str(vmap["count"][i, j]), ha="center", va="center", fontsize=5, color="grey")
    a0, a1 = vmap["axes"]
    ax.set_xlabel(f"{a0} (mm)", fontsize=8)
    ax.set_ylabel(f"{a1} (mm)" + (", from the wall" if a1 == "z" else ""), fontsize=8)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    if title:
        ax.set_title(title, fontsize=8)
    return mesh


def plot_wand_length_maps(maps: dict):
    """The wand-length error over the volume with the starting (top) and the adjusted (bottom) cameras.

    Parameters
    ----------
    maps : dict of str -> dict
        Axes (``"xy"``, ``"xz"``) -> :func:`vreelab.experiments.wand.wand_length_maps`' dict
        (``start``, ``wand``).

    Returns
    -------
    matplotlib Figure
    """
    planes = list(maps)
    if not planes:
        raise ValueError("maps: expected one or more planes' maps")
    fig, axes = plt.subplots(2, len(planes), figsize=(4.6 * len(planes) + 1.0, 7.0), squeeze=False,
                             layout="constrained")
    for r, (label, title) in enumerate((("start", "starting cameras"), ("wand", "wand-calibrated"))):
        top = max(np.nanmax(np.append(maps[p][label]["median"].ravel(), 0.0)) for p in planes) or None
        mesh = None
        for c, plane in enumerate(planes):
            view = "front view" if plane == "xy" else "top view" if plane == "xz" else plane
            mesh = plot_wand_length_map(axes[r, c], maps[plane][label], vmax=top, title=f"{title}, {view}")
        fig.colorbar(mesh, ax=axes[r, :].tolist(), shrink=0.8, label=f"median |length - L|, {title} (mm)")
    return fig


def plot_camera_errors(axes, table, bounds=None):
    """Bars of each camera's rotation and centre error against the truth, before and after.

    Parameters
    ----------
    axes : two matplotlib Axes
    table : pandas.DataFrame
        :func:`vreelab.experiments.wand.camera_table`.
    bounds : (float, float), optional
        The rotation (deg) and centre (mm) bounds, drawn as dashed lines.
    """
    x = np.arange(len(table))
    for ax, (quantity, unit), bound in zip(axes, (("rotation error", "deg"), ("centre error", "mm")),
                                           bounds or (None, None), strict=True):
        ax.bar(x - 0.2, table[f"{quantity} before ({unit})"], 0.4, label="starting cameras", color="tab:grey")
        ax.bar(x + 0.2, table[f"{quantity} after ({unit})"], 0.4, label="wand-calibrated", color="tab:blue")
        if bound is not None:
            ax.axhline(bound, color="k", ls="--", lw=1, label=f"bound {bound:g} {unit}")
        ax.set_yscale("log")
        ax.set_xticks(x, table["camera"], fontsize=8)
        ax.set_ylabel(f"{quantity} ({unit}), after alignment", fontsize=8)
        ax.legend(fontsize=7)


# ------------------------------------------------------------- fusion (beyond the thesis: IMU + optical)
#: Colours of the fusion figures: the truth black, the thesis' optical stream and the fused one in
#: Okabe & Ito's orange and blue (colour-blind safe), the gap grey.
FUSION_COLORS = {"truth": "black", "optical": "#E69F00", "fused": "#0072B2", "gap": "0.85"}


def plot_fusion_gap_path(axes, path: dict, components=None):
    """One limb's path through an optical gap: the truth, the optical stream and the fused stream
    with its +-2 std band, one axis per coordinate.

    Parameters
    ----------
    axes : sequence of matplotlib Axes
        One per coordinate drawn.
    path : dict
        :func:`vreelab.experiments.fusion.gap_path`.
    components : sequence of int, optional
        World axes drawn (0 x, 1 y, 2 z); default: the ones the truth moves most along.
    """
    truth = path["truth"]
    if components is None:
        components = np.argsort(-np.ptp(truth["xyz"], axis=0))[:len(axes)]
    t0, t1 = path["t0"], path["t1"]
    for ax, c in zip(axes, components, strict=False):
        ax.axvspan(0.0, t1 - t0, color=FUSION_COLORS["gap"], label="LED off (gap)")
        ax.plot(truth["t"] - t0, truth["xyz"][:, c], color=FUSION_COLORS["truth"], lw=1, label="truth")
        fused = path["fused"]
        if len(fused["t"]):
            band = 2.0 * fused["std"][:, c]
            ax.fill_between(fused["t"] - t0, fused["xyz"][:, c] - band, fused["xyz"][:, c] + band,
                            color=FUSION_COLORS["fused"], alpha=0.25, lw=0, label="fused +-2 std (reported)")
            ax.plot(fused["t"] - t0, fused["xyz"][:, c], color=FUSION_COLORS["fused"], lw=1,
                    label="fused (pose/, IMU rate)")
        optical = path["optical"]
        if len(optical["t"]):
            ax.plot(optical["t"] - t0, optical["xyz"][:, c], ".", ms=3, color=FUSION_COLORS["optical"],
                    label="optical (pos/, 60 Hz)")
        ax.set_ylabel(f"{'xyz'[c]} (mm, world)")
    axes[-1].set_xlabel("time since the gap's start (s)")
    axes[0].set_title(f"{path['gap'].limb}: a {path['gap'].length_s:g} s optical gap")
    axes[0].legend(fontsize=7, loc="best")


def plot_fusion_gap_errors(axes, curves, lengths, goal_mm=None, goal_length_s=None):
    """The 3-D position error against the time since the gap's start, one axis per gap length:
    every gap's optical and fused error, the fused stream's reported 3-D std dashed.

    Parameters
    ----------
    axes : sequence of matplotlib Axes
        One per gap length.
    curves : pandas.DataFrame
        :func:`vreelab.experiments.fusion.gap_curves`.
    lengths : sequence of float
        The gap lengths, s.
    goal_mm : float, optional
        Drawn as a dashed line on the axis of ``goal_length_s``.
    goal_length_s : float, optional
    """
    for ax, length in zip(axes, lengths, strict=True):
        part = curves[np.isclose(curves["length_s"].astype(float), length)]
        ax.axvspan(0.0, length, color=FUSION_COLORS["gap"])
        for (_seed, _limb, kind), each in part.groupby(["seed", "limb", "kind"], sort=False):
            label = f"{kind}" if not ax.get_legend_handles_labels()[1].count(kind) else None
            since = each["since_start_s"].to_numpy(float)
            # A hole in a stream (no message for more than 50 ms: 3 optical periods) is left blank.
            holes = np.flatnonzero(np.diff(since) > 0.05) + 1
            since = np.insert(since, holes, np.nan)
            error = np.insert(each["error_mm"].to_numpy(float), holes, np.nan)
            ax.plot(since, error, color=FUSION_COLORS[kind], lw=1, label=label)
            if kind == "fused" and np.isfinite(each["std_mm"]).any():
                std = np.insert(each["std_mm"].to_numpy(float), holes, np.nan)
                ax.plot(since, std, color=FUSION_COLORS[kind], lw=0.8, ls="--",
                        label=None if ax.get_legend_handles_labels()[1].count("fused std") else "fused std")
        if goal_mm is not None and goal_length_s is not None and np.isclose(length, goal_length_s):
            ax.axhline(goal_mm, color="k", ls=":", lw=1, label=f"goal {goal_mm:g} mm")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_title(f"{length:g} s gaps ({part.groupby(['seed', 'limb']).ngroups} of them)", fontsize=9)
        ax.set_xlabel("time since the gap's start (s)")
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize=7, loc="upper left")
    axes[0].set_ylabel("3-D position error (mm)")


def plot_fusion_rate_latency(axes, table):
    """Bars of the update rate and the latency of each stream beside the thesis' and the Vive's.

    Parameters
    ----------
    axes : two matplotlib Axes
    table : pandas.DataFrame
        :func:`vreelab.experiments.fusion.comparison_table` (``what, rate_hz, latency_ms, source``).
    """
    colors = {"vreelab": FUSION_COLORS["fused"], "thesis": FUSION_COLORS["optical"], "HTC Vive": "0.5"}
    for ax, column, unit in zip(axes, ("rate_hz", "latency_ms"), ("Hz", "ms"), strict=True):
        part = table[np.isfinite(table[column].astype(float))]
        y = np.arange(len(part))
        ax.barh(y, part[column], color=[colors.get(s, "tab:grey") for s in part["source"]])
        for k, value in enumerate(part[column]):
            ax.text(value, k, f" {value:.4g}", va="center", fontsize=7)
        ax.set_yticks(y, part["what"], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel(f"{'update rate' if unit == 'Hz' else 'latency'} ({unit})")
    axes[0].set_title("update rate", fontsize=9)
    axes[1].set_title("latency (motion to output; published figures)", fontsize=9)
