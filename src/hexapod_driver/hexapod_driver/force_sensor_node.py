"""Force-sensor driver, a managed (lifecycle) node: LCEL datagrams (UDP, 1 kHz) ->
/force_sensor/wrench + /force_sensor/cells.

Lifecycle (``/force_sensor/change_state``):

- UNCONFIGURED: no socket.
- ``configure``: binds the socket and starts the receive thread; samples are checked, counted and
  averaged (diagnostics, tare work) but nothing is published.
- ``activate`` (armed): each complete block (sample_rate_hz / control_rate_hz samples) is
  published at once, stamped with the sample time of its newest sample.
- ``deactivate``: publishing stops (the controller downstream then sees stale data and the
  bridge's command watchdog stops the hexapod if it is armed).
- ``cleanup`` / ``shutdown``: the socket closes.
- ``autostart`` (default false): configure and activate at start.

The receive thread blocks on the socket (no polling) and runs ``LoadCellPipeline`` on each
datagram (peer, format, sequence, range checks: dropped and counted). /force_sensor/tare
(std_srvs/Trigger, configured or active) averages the next ``tare_samples`` samples and subtracts
them from then on. /diagnostics once per ``diagnostics_period``, with the lifecycle state.
"""
import threading
import time

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.task import Future
from geometry_msgs.msg import WrenchStamped
from slosh_msgs.msg import LoadCellSample

from slosh_common import qos, topics
from slosh_common.node_main import Hosted, run_nodes
from hexapod_driver.load_cell_pipeline import (PARAMETERS, LoadCellPipeline, block_size_for,
                                               tare_wrench_text)
from hexapod_driver.load_cells import LoadCellGeometry
from slosh_common.diagnostics import Diagnostics
from slosh_common.params import declare_all
from slosh_common.stamps import to_time
from slosh_common.udp import udp_socket


SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
TARE_STREAM_WAIT_S = 10.0   # s of process time a tare waits for a load-cell stream that stopped


class ForceSensorNode(LifecycleNode):
    def __init__(self, **node_options):
        super().__init__('force_sensor', **node_options)
        p = declare_all(self, PARAMETERS)
        self.control_rate = p['control_rate_hz']
        self.autostart = p['autostart']
        self.sample_rate = p['sample_rate_hz']
        self.bind_address = bind_address = p['bind_address']
        self.bind_port = bind_port = p['bind_port']
        peer_address, peer_port = p['peer_address'], p['peer_port']
        geometry_file = p['geometry_file']
        cutoff = p['lowpass_cutoff_hz']
        self.tare_samples = p['tare_samples']
        tare_on_start = p['tare_on_start']
        max_force = p['max_cell_force']
        self.frame_id = p['frame_id']
        self.publish_cells = p['publish_cells']
        self.stale_after = p['stale_after']
        diag_period = p['diagnostics_period']

        self.geometry = LoadCellGeometry.load(geometry_file or None)
        block = block_size_for(self.sample_rate, self.control_rate)
        self.pipeline = LoadCellPipeline(self.geometry, block, 1.0 / self.sample_rate, cutoff,
                                         max_force, peer=(peer_address, peer_port))
        self.wrench_pub = qos.publisher(self, topics.WRENCH)
        self.cells_pub = qos.publisher(self, topics.LOAD_CELLS)
        # one message per publisher, filled and published per block in the receive thread
        # (publish serialises it at once)
        self.wrench_msg = WrenchStamped()
        self.wrench_msg.header.frame_id = self.frame_id
        self.cells_msg = LoadCellSample()
        self.cells_msg.header.frame_id = self.frame_id
        qos.service(self, topics.TARE, self._on_tare)
        self.diagnostics = Diagnostics(self, 'force_sensor: load cells',
                                       f'udp://{bind_address}:{bind_port} from {peer_address}')
        self._last_counters = {}
        self._last_diag_time = None
        self.create_timer(diag_period, self._on_diagnostics)

        self.sock = None
        self._thread = None
        self._running = False
        self._active = False
        self._lifecycle = 'unconfigured'
        self.publish_errors = 0
        self._tare_on_start = tare_on_start
        self.get_logger().info(
            f'force sensor (unconfigured; configure + activate via /{self.get_name()}/change_state'
            f'{"; autostart" if self.autostart else ""}): LCEL on {bind_address}:{bind_port} from '
            f'{peer_address}:{peer_port or "*"}; {self.sample_rate:g} Hz -> blocks of {block} -> '
            f'{self.control_rate:g} Hz; geometry {self.geometry.source}; '
            f'low-pass {cutoff or "off"}')

    # ---- lifecycle ------------------------------------------------------------------------
    def on_configure(self, state):
        try:
            self.sock = udp_socket(self.bind_address, self.bind_port, timeout=0.2)
        except OSError as error:
            self.get_logger().error(f'configure failed: LCEL socket {self.bind_address}:'
                                    f'{self.bind_port}: {error}')
            self.sock = None
            return FAILURE
        self._running = True
        if self._tare_on_start:
            self.pipeline.request_tare(self.tare_samples)
        self._thread = threading.Thread(target=self._receive, name='lcel-receive', daemon=True)
        self._thread.start()
        self._lifecycle = 'inactive'
        self.get_logger().info(f'configured: LCEL on {self.bind_address}:{self.bind_port} '
                               '(samples counted, nothing published until activated)')
        return SUCCESS

    def on_activate(self, state):
        self._active = True
        self._lifecycle = 'active'
        self.get_logger().info('activated: publishing the wrench')
        return SUCCESS

    def on_deactivate(self, state):
        self._active = False
        self._lifecycle = 'inactive'
        self.get_logger().info('deactivated: not publishing')
        return SUCCESS

    def on_cleanup(self, state):
        self._active = False
        self.close()
        self._lifecycle = 'unconfigured'
        self.get_logger().info('cleaned up: socket closed')
        return SUCCESS

    def on_shutdown(self, state):
        self._active = False
        self.close()
        self._lifecycle = 'finalized'
        return SUCCESS

    def on_error(self, state):
        self._active = False
        self.close()
        self._lifecycle = 'unconfigured'
        self.get_logger().error('lifecycle error: socket closed, not publishing')
        return SUCCESS

    def start_autostart(self):
        if self.trigger_configure() != SUCCESS or self.trigger_activate() != SUCCESS:
            self.get_logger().error('autostart failed')

    # ---- receive thread -------------------------------------------------------------------
    def _receive(self):
        while self._running:
            try:
                data, addr = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            except (OSError, AttributeError):
                if not self._running:
                    break
                continue
            block = self.pipeline.feed(data, addr)
            if block is not None and self._active:
                try:
                    self._publish(block)
                except Exception:  # noqa: BLE001 - the context goes away at shutdown
                    self.publish_errors += 1

    def _publish(self, block):
        stamp = to_time(block.time)
        msg = self.wrench_msg
        msg.header.stamp = stamp
        fx, fy, fz, mx, my, mz = block.wrench.tolist()
        force, torque = msg.wrench.force, msg.wrench.torque
        force.x, force.y, force.z = fx, fy, fz
        torque.x, torque.y, torque.z = mx, my, mz
        self.wrench_pub.publish(msg)
        if self.publish_cells:
            cells = self.cells_msg
            cells.header.stamp = stamp
            cells.sequence = int(block.sequence)
            # the block's own float64 arrays (new per block), taken as they are
            cells.force = block.forces
            cells.raw_force = block.raw_forces
            self.cells_pub.publish(cells)

    # ---- tare -----------------------------------------------------------------------------
    async def _on_tare(self, request, response):
        """Averages the next samples (the receive thread feeds them). A coroutine: it waits for
        them in a thread of its own, so the executor - in a node container every node's - runs
        on meanwhile instead of standing for the tare's half second."""
        n = int(self.get_parameter('tare_samples').value)
        if self.sock is None:
            response.success = False
            response.message = f'tare refused: not configured ({self._lifecycle})'
            self.get_logger().warning(response.message)
            return response
        done = self.pipeline.request_tare(n)
        finished = Future()
        threading.Thread(target=lambda: finished.set_result(
            self._wait_for_tare(done, 3.0 * n / self.sample_rate + 1.0)), name='tare-wait',
            daemon=True).start()
        if await finished:
            response.success = True
            response.message = f'tare over {n} samples: ' + tare_wrench_text(self.geometry,
                                                                              self.pipeline.offsets)
            self.get_logger().info(response.message)
        else:
            self.pipeline.cancel_tare()
            response.success = False
            timeout = 3.0 * n / self.sample_rate + 1.0
            response.message = (f'tare failed: fewer than {n} load-cell samples in {timeout:.1f} s '
                                f'(last problem: {self.pipeline.last_error or "none"})')
            self.get_logger().warn(response.message)
        return response

    def _wait_for_tare(self, done, timeout):
        """Wait for the tare's samples: ``timeout`` s of the samples' own time (the rig's clock,
        which this callback does not hold up: the receive thread feeds the pipeline), at most
        TARE_STREAM_WAIT_S of the process's time if the stream has stopped altogether."""
        start = self.pipeline.last_sample_time
        stopped_at = time.monotonic()
        last = start
        while not done.wait(0.02):
            now = self.pipeline.last_sample_time
            if now is not None and start is None:
                start = now
            if start is not None and now is not None and now - start > timeout:
                return False
            if now != last:
                last, stopped_at = now, time.monotonic()
            elif time.monotonic() - stopped_at > TARE_STREAM_WAIT_S:
                return False
        return True

    # ---- diagnostics ----------------------------------------------------------------------
    def _on_diagnostics(self):
        now = self.get_clock().now().nanoseconds * 1e-9
        counters = self.pipeline.counters()
        period = None if self._last_diag_time is None else now - self._last_diag_time
        values = dict(lifecycle=self._lifecycle, publish_errors=self.publish_errors)
        values.update(counters)
        if period:
            values['sample_rate_hz'] = ((counters['accepted']
                                         - self._last_counters.get('accepted', 0)) / period)
            values['publish_rate_hz'] = ((counters['blocks']
                                          - self._last_counters.get('blocks', 0)) / period)
        last = self.pipeline.last_sample_time
        age = None if last is None else now - last
        values['sample_age_s'] = 'none' if age is None else age
        values['stale'] = age is not None and age > self.get_parameter('stale_after').value
        values['last_problem'] = self.pipeline.last_error or 'none'
        values['tare_offsets_N'] = ', '.join(f'{o:.3f}' for o in self.pipeline.offsets)
        new_drops = self.pipeline.dropped - sum(self._last_counters.get(k, 0) for k in (
            'dropped_peer', 'dropped_malformed', 'dropped_sequence', 'dropped_range'))
        if self._lifecycle == 'unconfigured':
            level, message = Diagnostics.OK, 'unconfigured (socket closed)'
        elif age is None:
            level, message = Diagnostics.ERROR, 'no load-cell samples received'
        elif age > self.get_parameter('stale_after').value:
            level, message = Diagnostics.ERROR, f'load-cell data stale ({age:.3f} s old)'
        elif new_drops > 0:
            level, message = Diagnostics.WARN, (f'{new_drops} datagrams dropped: '
                                                f'{self.pipeline.last_error}')
        elif not self._active:
            level, message = Diagnostics.OK, 'receiving; not publishing (inactive)'
        else:
            level, message = Diagnostics.OK, 'streaming'
        self.diagnostics.publish(level, message, values)
        self._last_counters, self._last_diag_time = counters, now

    def close(self):
        self._running = False
        if self.sock is not None:
            try:
                self.sock.close()
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.sock = self._thread = None


HOSTED = Hosted(ForceSensorNode, start=lambda n: n.start_autostart() if n.autostart else None,
                close=lambda n: n.close())


def main(args=None):
    run_nodes([HOSTED], args)


if __name__ == '__main__':
    main()
