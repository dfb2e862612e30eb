/* The tuna fish board's firmware: the 1 kHz scheduler around the portable core.
 *
 * SysTick interrupts at 1 kHz and counts; the main loop runs one core tick per count, in
 * order, never two at once: read the ADC (Hall, currents, bus), hand the bytes received since
 * the last tick to the core, run the core's tick (watchdog, limits, frames due), set the
 * bridges, read the IMU for the next tick. In between it moves bytes to the UART and sleeps
 * (WFI) until the next interrupt. Board time is the tick count: 1 ms per tick, so a late
 * tick (the loop more than one tick behind) is run late, not skipped, and counted. */
#include <string.h>

#include "board.h"
#include "tj_board.h"

static tj_board g_board;
static tj_sensors g_sensors;

/* Worst and mean core time per tick (receive + tick), in the cycle counter's units. */
static uint32_t g_worst_cycles, g_sum_cycles, g_n_cycles, g_bad_timings;

/* The debug line, formatted by hand: no printf (newlib's allocates). */
static char *put_str(char *p, const char *s)
{
    while (*s) {
        *p++ = *s++;
    }
    return p;
}

static char *put_u32(char *p, const char *label, uint32_t v)
{
    char digits[10];
    int n = 0;
    p = put_str(p, label);
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) {
        *p++ = digits[--n];
    }
    return p;
}

static void status_line(uint32_t tick)
{
    char line[320];
    char *p = line;
    const tj_board_counters *c = &g_board.counters;
    const tj_link_stats *s = &g_board.parser.stats;
    p = put_u32(p, "tuna-fw t_s=", tick / 1000u);
    p = put_u32(p, " core_worst=", g_worst_cycles);
    p = put_u32(p, " core_mean=", g_n_cycles ? g_sum_cycles / g_n_cycles : 0u);
    p = put_str(p, " unit=");
    p = put_str(p, cycles_source());
    p = put_u32(p, " rx_bytes=", s->bytes);
    p = put_u32(p, " frames=", s->frames);
    p = put_u32(p, " bad_crc=", s->bad_crc);
    p = put_u32(p, " commands=", c->commands);
    p = put_u32(p, " trips=", c->trips);
    p = put_u32(p, " tx_dropped=", g_health.tx_dropped_frames);
    p = put_u32(p, " late_ticks=", g_health.late_ticks);
    p = put_u32(p, " rcc_emulated=", g_health.rcc_emulated);
    p = put_u32(p, " imu=", g_health.imu_present);
    p = put_u32(p, " adc_timeouts=", g_health.adc_timeouts);
    p = put_u32(p, " bad_timings=", g_bad_timings);
    p = put_str(p, "\r\n");
    *p = 0;
    debug_write(line);
    g_sum_cycles = 0;
    g_n_cycles = 0;
}

int main(void)
{
    clock_init();
    gpio_init();
    pwm_init();
    host_uart_init();
    debug_uart_init();
    adc_init();
    imu_init();
    iwdg_init();
    cycles_init();
    tj_board_params prm = {0, BOARD_BUS_MV, 1000u, BOARD_STOP_COUNTS,
                           {BOARD_HALL_ZERO, BOARD_HALL_ZERO, BOARD_HALL_ZERO},
                           0, 0, 0}; /* no ground truth; real time (no lockstep) */
    prm.session = random_session();
    tj_board_init(&g_board, &prm, host_uart_write, NULL);
    debug_write("tuna-fw: boot\r\n");
    adc_read(&g_sensors);
    imu_read(&g_sensors);
    systick_init(1000u);
    tj_board_boot(&g_board, &g_sensors);

    uint32_t done = 0;
    for (;;) {
        uint32_t now = g_ticks;
        if (now != done) {
            if (now - done > 1u) {
                g_health.late_ticks++;
            }
            done++;
            iwdg_kick();
            adc_read(&g_sensors);
            uint8_t rx[256];
            uint32_t t0 = cycles_now();
            size_t n;
            while ((n = host_uart_read(rx, sizeof rx)) > 0) {
                tj_board_receive(&g_board, rx, n);
            }
            tj_drive drive;
            tj_board_tick(&g_board, &g_sensors, &drive);
            uint32_t dt = cycles_now() - t0;
            pwm_apply(&drive, g_sensors.bus_mv);
            if (dt < 0x80000000u) { /* a reading that went backwards (QEMU's SysTick) is
                                      * dropped, counted in g_bad_timings */
                g_worst_cycles = dt > g_worst_cycles ? dt : g_worst_cycles;
                g_sum_cycles += dt;
                g_n_cycles++;
            } else {
                g_bad_timings++;
            }
            if (g_health.imu_present) {
                imu_read(&g_sensors);
            } else if (done % 1000u == 0u && !g_health.rcc_emulated) {
                imu_init(); /* a sensor plugged in late, or back after a glitch */
            }
            if (done % 1000u == 0u) {
                status_line(done);
            }
            continue;
        }
        host_uart_poll_tx();
        debug_poll_tx();
        if (!host_uart_tx_pending()) {
            __asm volatile("wfi");
        }
    }
}
