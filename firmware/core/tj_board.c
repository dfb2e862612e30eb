/* Board logic of the tuna H-bridge board (tj_board.h), on integer board time; the emulator
 * (src/tuna_sim/tuna_sim/board.py) runs this code, lockstep included. */
#include "tj_board.h"

#include <string.h>

static void send(tj_board *b, uint8_t msg_id, const uint8_t *payload, uint8_t n)
{
    uint8_t frame[TJ_MAX_FRAME];
    size_t len = tj_sequencer_frame(&b->seq, frame, msg_id, payload, n);
    b->counters.tx_bytes += (uint32_t)len;
    if (b->write != NULL) {
        b->write(b->write_ctx, frame, len);
    }
}

static void send_error(tj_board *b, uint8_t code, uint16_t seq, uint32_t count)
{
    uint8_t p[TJ_LEN_ERROR];
    tj_pack_error(p, code, seq, (uint16_t)(count > 0xFFFFu ? 0xFFFFu : count));
    send(b, TJ_MSG_ERROR, p, TJ_LEN_ERROR);
}

/* An ERROR of this code unless one went out less than 0.1 s ago. */
static void error_holdoff(tj_board *b, uint8_t code, uint16_t seq, uint32_t count)
{
    if (b->error_sent[code] && b->t_us - b->error_t[code] < TJ_ERROR_HOLDOFF_US) {
        return;
    }
    b->error_sent[code] = 1;
    b->error_t[code] = b->t_us;
    send_error(b, code, seq, count);
}

static void send_hello(tj_board *b)
{
    tj_hello h = {TJ_VERSION, TJ_ROLE_BOARD, b->prm.session};
    uint8_t p[TJ_LEN_HELLO];
    send(b, TJ_MSG_HELLO, p, tj_pack_hello(p, &h));
}

void tj_board_init(tj_board *b, const tj_board_params *prm, tj_write_fn write, void *ctx)
{
    memset(b, 0, sizeof *b);
    b->prm = *prm;
    if (b->prm.tick_us == 0) {
        b->prm.tick_us = 1000u;
    }
    b->write = write;
    b->write_ctx = ctx;
    tj_parser_init(&b->parser);
    b->config.telemetry_hz = TJ_DEFAULT_TELEMETRY_HZ;
    b->config.watchdog_ms = TJ_DEFAULT_WATCHDOG_MS;
    b->config.max_mv = prm->bus_mv > 32767u ? 32767u : prm->bus_mv;
    b->config.max_ma = TJ_DEFAULT_MAX_MA;
    /* the fish has no ground truth; the emulator's board sends it unless told otherwise */
    b->config.flags = prm->has_ground_truth ? (uint8_t)TJ_CONFIG_GROUND_TRUTH : 0u;
}

unsigned tj_config_problems(const tj_config *c)
{
    unsigned p = 0;
    if (c->telemetry_hz < 10u || c->telemetry_hz > 1000u) {
        p |= 1u;
    }
    if (c->watchdog_ms < 10u || c->watchdog_ms > 1000u) {
        p |= 2u;
    }
    if (c->max_mv > 32767u) {
        p |= 4u;
    }
    if (c->max_ma > 32767u) {
        p |= 8u;
    }
    return p;
}

int tj_board_coils_enabled(const tj_board *b)
{
    return b->enable_mask != 0 && !b->tripped;
}

uint16_t tj_board_status(const tj_board *b)
{
    uint16_t s = b->status_sticky;
    if (tj_board_coils_enabled(b)) {
        s |= TJ_STATUS_COILS_ENABLED;
    }
    if (b->tripped) {
        s |= TJ_STATUS_WATCHDOG;
    }
    if (b->configured) {
        s |= TJ_STATUS_CONFIGURED;
    }
    return s;
}

static void apply_command(tj_board *b, const tj_coil_command *c, uint16_t seq)
{
    b->counters.commands++;
    int32_t lim = b->config.max_mv < b->prm.bus_mv ? b->config.max_mv : b->prm.bus_mv;
    int limited = 0;
    for (unsigned k = 0; k < TJ_N_JOINTS; k++) {
        int32_t v = c->mv[k];
        if (v > lim || v < -lim) {
            limited = 1;
            v = v > 0 ? lim : -lim;
        }
        b->cmd_mv[k] = (int16_t)v;
    }
    if (limited) {
        b->counters.voltage_limited++;
        b->status_sticky |= TJ_STATUS_VOLTAGE_LIMITED;
    }
    b->enable_mask = c->enable_mask & ((1u << TJ_N_JOINTS) - 1u);
    b->drive_mode = c->drive_mode;
    b->has_cmd = 1;
    b->last_cmd_us = b->t_us;
    b->last_cmd_seq = seq;
    b->tripped = 0;
}

uint32_t tj_board_period_ticks(const tj_board *b, const tj_config *c)
{
    uint32_t step = (uint32_t)c->telemetry_hz * b->prm.tick_us;
    if (c->telemetry_hz == 0u || 1000000u % step != 0u) {
        return 0u;
    }
    uint32_t n = 1000000u / step;
    return n >= 1u && n >= b->prm.command_delay_ticks ? n : 0u;
}

static void send_telemetry(tj_board *b);

void tj_board_resend(tj_board *b)
{
    if (!b->waiting) {
        return;
    }
    tj_telemetry t = b->pending;
    t.status = tj_board_status(b);
    t.last_cmd_seq = b->last_cmd_seq;
    b->status_sticky = 0;
    uint8_t p[TJ_LEN_TELEMETRY];
    send(b, TJ_MSG_TELEMETRY, p, tj_pack_telemetry(p, &t));
    b->counters.resends++;
    if (b->on_telemetry != NULL) {
        b->in_resend = 1;
        b->on_telemetry(b->telemetry_ctx, &t);
        b->in_resend = 0;
    }
}

uint32_t tj_board_ticks_due(const tj_board *b)
{
    return b->step_ticks_left;
}

static void handle_config(tj_board *b, const tj_frame *f)
{
    tj_config c;
    tj_unpack_config(f->payload, &c);
    if (tj_config_problems(&c) || (b->prm.lockstep && tj_board_period_ticks(b, &c) == 0u)) {
        b->counters.configs_rejected++;
        error_holdoff(b, TJ_ERR_CONFIG_REJECTED, f->seq, b->counters.configs_rejected);
        return;
    }
    /* in force: ground truth only if the board has it (the fish has none); the board's own
     * timing whatever the host asked */
    c.flags = (uint8_t)(((b->prm.has_ground_truth && (c.flags & TJ_CONFIG_GROUND_TRUTH))
                             ? TJ_CONFIG_GROUND_TRUTH : 0u) |
                        (b->prm.lockstep ? TJ_CONFIG_LOCKSTEP : 0u));
    b->config = c;
    b->configured = 1;
    /* restart the telemetry grid at the new rate from the next grid point */
    b->next_telemetry_k =
        ((b->t_us + b->prm.tick_us / 2u) * (uint64_t)c.telemetry_hz) / 1000000u + 1u;
    b->counters.configs++;
    uint8_t p[TJ_LEN_CONFIG];
    send(b, TJ_MSG_CONFIG_ACK, p, tj_pack_config(p, &c));
    tj_board_resend(b); /* lockstep: the host is configured, it takes the waiting step now */
}

static void on_frame(void *ctx, const tj_frame *f)
{
    tj_board *b = ctx;
    switch (f->msg_id) {
    case TJ_MSG_HELLO: {
        tj_hello h;
        tj_unpack_hello(f->payload, &h);
        if (h.role == TJ_ROLE_HOST) {
            b->counters.hellos++;
            send_hello(b);
        }
        break;
    }
    case TJ_MSG_COIL_COMMAND: {
        tj_coil_command c;
        tj_unpack_coil(f->payload, &c);
        apply_command(b, &c, f->seq);
        break;
    }
    case TJ_MSG_STEP: { /* a real-time board takes a STEP as a coil command */
        tj_step s;
        tj_unpack_step(f->payload, &s);
        if (!b->prm.lockstep) {
            apply_command(b, &s.command, f->seq);
        } else if (!b->waiting || s.t_us != b->pending.t_us) {
            b->counters.stale_steps++; /* a repeat that crossed a resend, or an old one */
        } else {
            b->waiting = 0;
            b->step_cmd = s.command;
            b->step_seq = f->seq;
            b->step_applied = 0;
            b->step_ticks_done = 0;
            b->step_ticks_left = tj_board_period_ticks(b, &b->config);
        }
        break;
    }
    case TJ_MSG_CONFIG:
        handle_config(b, f);
        break;
    default: /* heartbeats prove the link only: they do not feed the watchdog */
        break;
    }
}

size_t tj_board_receive(tj_board *b, const uint8_t *data, size_t n)
{
    size_t used = n;
    if (!b->prm.lockstep) {
        tj_parser_feed(&b->parser, data, n, on_frame, b);
    } else { /* byte by byte: stop right after a STEP that starts a step */
        used = 0;
        while (used < n && b->step_ticks_left == 0u) {
            tj_parser_feed(&b->parser, data + used, 1u, on_frame, b);
            used++;
        }
    }
    const tj_link_stats *s = &b->parser.stats;
    const uint32_t counts[4] = {s->bad_crc, s->bad_length, s->unknown_id,
                                s->bad_version + s->v1_frames};
    static const uint8_t codes[4] = {TJ_ERR_BAD_CRC, TJ_ERR_BAD_LENGTH, TJ_ERR_UNKNOWN_ID,
                                     TJ_ERR_BAD_VERSION};
    for (unsigned i = 0; i < 4; i++) {
        if (counts[i] > b->rx_seen[codes[i]]) {
            b->rx_seen[codes[i]] = counts[i];
            b->status_sticky |= TJ_STATUS_RX_ERRORS;
            error_holdoff(b, codes[i], 0, counts[i]);
        }
    }
    return used;
}

static void send_telemetry(tj_board *b)
{
    tj_telemetry t;
    const tj_sensors *s = &b->sensors;
    t.t_us = (uint32_t)b->t_us;
    memcpy(t.hall, s->hall, sizeof t.hall);
    memcpy(t.gyro, s->gyro, sizeof t.gyro);
    memcpy(t.accel, s->accel, sizeof t.accel);
    memcpy(t.current_ma, s->current_ma, sizeof t.current_ma);
    t.bus_mv = s->bus_mv;
    t.status = tj_board_status(b);
    t.last_cmd_seq = b->last_cmd_seq;
    b->status_sticky = 0; /* sticky flags cover one telemetry period */
    uint8_t p[TJ_LEN_TELEMETRY];
    send(b, TJ_MSG_TELEMETRY, p, tj_pack_telemetry(p, &t));
    b->counters.telemetry_sent++;
    if (b->prm.lockstep) {
        b->pending = t; /* then wait for its answer */
        b->waiting = 1;
    }
    if (b->on_telemetry != NULL) {
        b->on_telemetry(b->telemetry_ctx, &t);
    }
}

static void emit(tj_board *b)
{
    uint64_t k = ((b->t_us + b->prm.tick_us / 2u) * (uint64_t)b->config.telemetry_hz) /
                 1000000u;
    if (k >= b->next_telemetry_k && !b->prm.lockstep) { /* lockstep: the step sends it */
        b->next_telemetry_k = k + 1u;
        send_telemetry(b);
    }
    if (b->t_us >= b->next_heartbeat_us) {
        b->next_heartbeat_us = b->t_us + TJ_HEARTBEAT_PERIOD_US;
        uint8_t state = b->tripped ? 2u : (tj_board_coils_enabled(b) ? 1u : 0u);
        uint8_t p[TJ_LEN_HEARTBEAT];
        send(b, TJ_MSG_HEARTBEAT, p, tj_pack_heartbeat(p, (uint32_t)b->t_us, state));
    }
}

void tj_board_boot(tj_board *b, const tj_sensors *s)
{
    b->sensors = *s;
    send_hello(b); /* the boot announcement */
    if (b->prm.lockstep) {
        send_telemetry(b); /* the sample of board time 0, then wait for its answer */
    } else {
        emit(b); /* the telemetry of board time 0 and the first heartbeat */
    }
}

static void watchdog(tj_board *b)
{
    if (b->tripped || !b->has_cmd || b->enable_mask == 0) {
        return;
    }
    if (b->t_us - b->last_cmd_us >= (uint64_t)b->config.watchdog_ms * 1000u) {
        b->tripped = 1;
        /* sticky: the next telemetry says WATCHDOG even if a command re-armed it meanwhile
         * (its ERROR may have gone into the silence that tripped it) */
        b->status_sticky |= TJ_STATUS_WATCHDOG;
        b->enable_mask = 0;
        memset(b->cmd_mv, 0, sizeof b->cmd_mv);
        b->counters.trips++;
        b->counters.last_trip_cmd_us = b->last_cmd_us;
        b->counters.last_trip_us = b->t_us;
        send_error(b, TJ_ERR_WATCHDOG, b->last_cmd_seq, b->counters.trips);
    }
}

static int beyond_stop(const tj_board *b, unsigned k)
{
    if (b->prm.stop_counts == 0) {
        return 0;
    }
    /* the difference wrapped to one turn, so a zero near 0 or 4095 works */
    int32_t c = ((int32_t)b->sensors.hall[k] - (int32_t)b->prm.hall_zero[k] +
                 (int32_t)(TJ_HALL_COUNTS / 2u)) & (int32_t)(TJ_HALL_COUNTS - 1u);
    c -= (int32_t)(TJ_HALL_COUNTS / 2u);
    return c > (int32_t)b->prm.stop_counts || c < -(int32_t)b->prm.stop_counts;
}

void tj_board_set_telemetry_hook(tj_board *b, tj_telemetry_fn fn, void *ctx)
{
    b->on_telemetry = fn;
    b->telemetry_ctx = ctx;
}

void tj_board_send(tj_board *b, uint8_t msg_id, const uint8_t *payload, uint8_t n)
{
    send(b, msg_id, payload, n);
}

void tj_board_tick(tj_board *b, const tj_sensors *s, tj_drive *out)
{
    tj_board_tick_begin(b, s, out);
    tj_board_tick_end(b, s);
}

/* Lockstep: the STEP's command once the previous one has been held for the delay. */
static void step_apply_due(tj_board *b)
{
    if (b->step_ticks_left + b->step_ticks_done > 0u && !b->step_applied &&
        b->step_ticks_done >= b->prm.command_delay_ticks) {
        b->step_applied = 1;
        apply_command(b, &b->step_cmd, b->step_seq);
    }
}

void tj_board_tick_begin(tj_board *b, const tj_sensors *s, tj_drive *out)
{
    b->sensors = *s;
    if (b->step_ticks_left > 0u) {
        step_apply_due(b);
    }
    watchdog(b);
    tj_drive d = {{0, 0, 0}, 0, b->drive_mode};
    int over = 0;
    for (unsigned k = 0; k < TJ_N_JOINTS; k++) {
        int32_t i = s->current_ma[k];
        int over_k = i > (int32_t)b->config.max_ma || i < -(int32_t)b->config.max_ma;
        over |= over_k; /* any coil, driven or not (board.py) */
        if (!((unsigned)b->enable_mask >> k & 1u) || over_k) {
            continue;
        }
        if (beyond_stop(b, k)) {
            b->counters.stop_cuts++;
            continue;
        }
        d.mv[k] = b->cmd_mv[k];
        d.on_mask |= (uint8_t)(1u << k);
    }
    if (over) {
        b->counters.overcurrent_ticks++;
        b->status_sticky |= TJ_STATUS_OVERCURRENT;
        error_holdoff(b, TJ_ERR_OVERCURRENT, 0, b->counters.overcurrent_ticks);
    }
    b->drive = d;
    if (out != NULL) {
        *out = d;
    }
}

int tj_board_telemetry_due(const tj_board *b)
{
    if (b->prm.lockstep) {
        return b->step_ticks_left == 1u;
    }
    uint64_t t = b->t_us + b->prm.tick_us;
    uint64_t k = ((t + b->prm.tick_us / 2u) * (uint64_t)b->config.telemetry_hz) / 1000000u;
    return k >= b->next_telemetry_k;
}

void tj_board_tick_end_silent(tj_board *b)
{
    b->t_us += b->prm.tick_us;
}

void tj_board_tick_end(tj_board *b, const tj_sensors *s)
{
    b->sensors = *s;
    b->t_us += b->prm.tick_us;
    emit(b);
    if (b->step_ticks_left > 0u) {
        b->step_ticks_done++;
        if (--b->step_ticks_left == 0u) {
            step_apply_due(b); /* a delay of the whole period: applied at its end */
            b->step_ticks_done = 0;
            b->counters.steps++;
            send_telemetry(b);
        }
    }
}
