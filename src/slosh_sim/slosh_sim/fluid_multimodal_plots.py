"""Pictures of the multimodal free surface: a recorder of wall wave heights, loads and surface
snapshots during a run, the report figure drawn from it, and the replay of a recorded tank
acceleration through the (deterministic) model, which shows the surface the rig simulated.
The model itself is ``slosh_sim.fluid_multimodal``."""
import numpy as np

from slosh_sim.fluid_multimodal import FluidModelError, make_multimodal


class SurfaceRecorder:
    """Collects what the run report draws: wall wave heights at +x and -x, the loads, and
    free-surface snapshots at chosen times. Call ``sample(t)`` after each ``step``."""

    def __init__(self, model, snapshot_times=(), grid=41, every=1):
        self.model = model
        self.snapshot_times = sorted(float(t) for t in snapshot_times)
        self.grid = int(grid)
        self.every = max(1, int(every))
        self.time, self.wall, self.wall_opposite, self.fx, self.fz, self.my = [], [], [], [], [], []
        self.acceleration = []
        self.snapshots = []           # (t, X, Y, Z)
        self._count = 0

    def sample(self, t, acceleration=float('nan')):
        self._count += 1
        if self._count % self.every == 0:
            fx, fz, my = self.model.force()
            plus, minus = self.model.wall_heights()
            self.time.append(float(t))
            self.wall.append(plus)
            self.wall_opposite.append(minus)
            self.fx.append(fx)
            self.fz.append(fz)
            self.my.append(my)
            self.acceleration.append(float(acceleration))
        pending = self.snapshot_times[len(self.snapshots):]
        if pending and t >= pending[0] and hasattr(self.model, 'surface_grid'):
            self.snapshots.append((float(t),) + tuple(self.model.surface_grid(self.grid)))


def plot_surface_report(recorder, path, title=''):
    """PNG: free-surface snapshots (top row) above the wall wave-height trace and the x force
    (bottom), snapshot instants marked. Returns the path."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from pathlib import Path

    path = Path(path)
    snaps = recorder.snapshots
    ncol = max(len(snaps), 1)
    fig = plt.figure(figsize=(max(8.0, 2.6 * ncol), 7.5), dpi=110)
    grid = fig.add_gridspec(3, ncol, height_ratios=(1.25, 1.0, 1.0), hspace=0.45, wspace=0.3)
    zmax = max([float(np.nanmax(np.abs(s[3]))) for s in snaps] + [1e-6])
    for j, (t, xx, yy, zz) in enumerate(snaps):
        ax = fig.add_subplot(grid[0, j])
        im = ax.pcolormesh(xx, yy, zz * 1e3, cmap='RdBu_r', vmin=-zmax * 1e3, vmax=zmax * 1e3,
                           shading='auto')
        ax.set_aspect('equal')
        ax.set_title(f't = {t:.2f} s', fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        if j == ncol - 1:
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label='elevation (mm)')
    t = np.asarray(recorder.time)
    ax1 = fig.add_subplot(grid[1, :])
    ax1.plot(t, np.asarray(recorder.wall) * 1e3, label='wall +x', lw=1.0)
    ax1.plot(t, np.asarray(recorder.wall_opposite) * 1e3, label='wall -x', lw=0.8, alpha=0.7)
    ax1.set_ylabel('wave height (mm)')
    ax1.legend(loc='upper right', fontsize=8)
    ax1.grid(alpha=0.3)
    ax2 = fig.add_subplot(grid[2, :], sharex=ax1)
    ax2.plot(t, recorder.fx, color='k', lw=1.0, label='Fx liquid on tank')
    ax2.set_ylabel('force (N)')
    ax2.set_xlabel('time (s)')
    ax2.grid(alpha=0.3)
    acc = np.asarray(recorder.acceleration)
    if np.any(np.isfinite(acc)):
        ax3 = ax2.twinx()
        ax3.plot(t, acc, color='tab:orange', lw=0.8, alpha=0.8)
        ax3.set_ylabel('tank accel (m/s$^2$)', color='tab:orange')
    for s in snaps:
        for ax in (ax1, ax2):
            ax.axvline(s[0], color='grey', lw=0.6, ls='--')
    fig.suptitle(title or f'{getattr(recorder.model, "name", "fluid")} free surface', fontsize=11)
    fig.savefig(path)
    plt.close(fig)
    return path


def replay_surface_report(case, times, accelerations, path, snapshot_times=None, title='',
                          initial_displacement=0.0, dt=1e-3, **options):
    """Re-run the model on a recorded tank acceleration (e.g. /sim/truth hexapod_acceleration,
    linearly interpolated onto ``dt``) and draw ``plot_surface_report``: the model is
    deterministic, so this shows the free surface the rig simulated (exactly for a 1 kHz record,
    closely for the drive's smooth acceleration sampled at 100 Hz). ``case`` is the plant the rig
    simulated (``case.truth()``). Returns (path, recorder)."""
    t = np.asarray(times, dtype=float)
    acc = np.asarray(accelerations, dtype=float)
    if t.ndim != 1 or t.shape != acc.shape or t.size < 2 or not np.all(np.diff(t) > 0):
        raise FluidModelError('replay needs increasing times and accelerations of the same length')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(acc))):
        raise FluidModelError('replay: times and accelerations must be finite')
    grid = np.arange(t[0], t[-1], dt)
    a_grid = np.interp(grid + 0.5 * dt, t, acc)
    model = make_multimodal(case, **options)
    model.reset(displacement=initial_displacement)
    if snapshot_times is None:
        snapshot_times = t[0] + (t[-1] - t[0]) * np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    rec = SurfaceRecorder(model, snapshot_times=snapshot_times, every=max(1, int(0.01 / dt)))
    for k, a in enumerate(a_grid):
        model.step(dt, a)
        rec.sample(grid[k] + dt, acceleration=a)
    label = title or f'{case.name}: multimodal free surface (replayed acceleration)'
    if not model.in_range:
        label += f'  [max wall {model.max_wall_elevation:.2f} m: beyond the trusted range]'
    return plot_surface_report(rec, path, label), rec
