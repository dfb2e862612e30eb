/* Host unit tests of the firmware core (gcc): protocol codec, parser, sequence rules and the
 * board logic. Prints "N passed, N failed" and exits non-zero on a failure
 * (tests/test_firmware_core.py builds and runs it). */
#include <stdio.h>
#include <string.h>

#include "tj_board.h"
#include "tj_protocol.h"

static int passed, failed;

#define CHECK(cond)                                                          \
    do {                                                                     \
        if (cond) {                                                          \
            passed++;                                                        \
        } else {                                                             \
            failed++;                                                        \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);           \
        }                                                                    \
    } while (0)

/* ------------------------------------------------------------------ collectors */
#define MAX_GOT 2048
typedef struct {
    int n;
    uint8_t id[MAX_GOT];
    uint16_t seq[MAX_GOT];
    uint8_t payload[MAX_GOT][TJ_MAX_PAYLOAD];
} got_t;

static void collect(void *ctx, const tj_frame *f)
{
    got_t *g = ctx;
    if (g->n < MAX_GOT) {
        g->id[g->n] = f->msg_id;
        g->seq[g->n] = f->seq;
        memcpy(g->payload[g->n], f->payload, f->len);
        g->n++;
    }
}

/* The board's output, parsed as the host parses it. */
typedef struct {
    tj_parser parser;
    got_t got;
} host_t;

static void host_write(void *ctx, const uint8_t *data, size_t n)
{
    host_t *h = ctx;
    tj_parser_feed(&h->parser, data, n, collect, &h->got);
}

static int count_id(const got_t *g, uint8_t id)
{
    int c = 0;
    for (int i = 0; i < g->n; i++) {
        c += g->id[i] == id;
    }
    return c;
}

static int last_of(const got_t *g, uint8_t id)
{
    for (int i = g->n - 1; i >= 0; i--) {
        if (g->id[i] == id) {
            return i;
        }
    }
    return -1;
}

static size_t frame_of(uint8_t *out, uint8_t id, uint16_t seq, const uint8_t *p, uint8_t n)
{
    return tj_encode_frame(out, id, seq, p, n);
}

/* ------------------------------------------------------------------ protocol */
static void test_crc(void)
{
    const uint8_t check[] = "123456789";
    CHECK(tj_crc32c(check, 9) == TJ_CRC32C_CHECK);
    CHECK(tj_crc16(check, 9) == 0x29B1u);
    uint8_t buf[32];
    /* RFC 3720 B.4 */
    memset(buf, 0, sizeof buf);
    CHECK(tj_crc32c(buf, 32) == 0x8A9136AAu);
    memset(buf, 0xFF, sizeof buf);
    CHECK(tj_crc32c(buf, 32) == 0x62A8AB43u);
    for (int i = 0; i < 32; i++) {
        buf[i] = (uint8_t)i;
    }
    CHECK(tj_crc32c(buf, 32) == 0x46DD794Eu);
    for (int i = 0; i < 32; i++) {
        buf[i] = (uint8_t)(31 - i);
    }
    CHECK(tj_crc32c(buf, 32) == 0x113FDB5Cu);
}

static void test_roundtrip_and_noise(void)
{
    tj_telemetry t = {0xDEADBEEFu, {1, 2, 4095}, {-1, 0, 32767}, {-32768, 5, 6},
                      {100, -200, 300}, 13500, 0x13, 65535};
    uint8_t p[TJ_MAX_PAYLOAD], stream[256];
    uint8_t n = tj_pack_telemetry(p, &t);
    CHECK(n == TJ_LEN_TELEMETRY);
    size_t len = 0;
    const uint8_t noise[] = {0xA5, 0x5A, 0x02, 0x02, 0x22, 0x00, 0xA5, 0x13, 0xA5};
    memcpy(stream, noise, sizeof noise);
    len += sizeof noise;
    len += frame_of(stream + len, TJ_MSG_TELEMETRY, 7, p, n);
    CHECK(len == sizeof noise + 45u);
    for (size_t chunk = 1; chunk <= 64; chunk *= 2) {
        tj_parser ps;
        got_t g = {0};
        tj_parser_init(&ps);
        for (size_t i = 0; i < len; i += chunk) {
            size_t k = len - i < chunk ? len - i : chunk;
            tj_parser_feed(&ps, stream + i, k, collect, &g);
        }
        uint8_t pad[TJ_MAX_FRAME] = {0};
        tj_parser_feed(&ps, pad, sizeof pad, collect, &g);
        CHECK(g.n == 1 && g.id[0] == TJ_MSG_TELEMETRY && g.seq[0] == 7);
        tj_telemetry u;
        tj_unpack_telemetry(g.payload[0], &u);
        CHECK(u.t_us == t.t_us && u.hall[2] == 4095 && u.gyro[2] == 32767 &&
              u.accel[0] == -32768 && u.current_ma[1] == -200 && u.bus_mv == 13500 &&
              u.status == 0x13 && u.last_cmd_seq == 65535);
        /* the false start (a telemetry header) ran into the real frame: one bad CRC */
        CHECK(ps.stats.bad_crc == 1 && ps.stats.frames == 1);
        CHECK(ps.stats.bytes == len + sizeof pad);
    }
}

static void test_rejections(void)
{
    uint8_t stream[128], p[TJ_LEN_HEARTBEAT];
    tj_pack_heartbeat(p, 5, 1);
    size_t n = 0;
    n += frame_of(stream + n, TJ_MSG_HEARTBEAT, 0, p, TJ_LEN_HEARTBEAT);
    stream[n - 1] ^= 0x01; /* bad CRC */
    n += frame_of(stream + n, TJ_MSG_HEARTBEAT, 1, p, TJ_LEN_HEARTBEAT);
    stream[n - 16 + 4] = 6; /* bad length */
    n += frame_of(stream + n, 0x42, 0, p, TJ_LEN_HEARTBEAT); /* unknown id */
    n += frame_of(stream + n, TJ_MSG_HEARTBEAT, 2, p, TJ_LEN_HEARTBEAT);
    stream[n - 14] = 3; /* version 3: bad version */
    /* a valid v1 frame: version 1, CRC-16 */
    size_t v1 = n;
    stream[n++] = TJ_START0;
    stream[n++] = TJ_START1;
    stream[n++] = 1;
    stream[n++] = TJ_MSG_HEARTBEAT;
    stream[n++] = TJ_LEN_HEARTBEAT;
    stream[n++] = 0;
    stream[n++] = 0;
    memcpy(stream + n, p, TJ_LEN_HEARTBEAT);
    n += TJ_LEN_HEARTBEAT;
    uint16_t c = tj_crc16(stream + v1 + 2, n - v1 - 2);
    stream[n++] = (uint8_t)(c & 0xFF);
    stream[n++] = (uint8_t)(c >> 8);
    n += frame_of(stream + n, TJ_MSG_HEARTBEAT, 3, p, TJ_LEN_HEARTBEAT); /* good */
    tj_parser ps;
    got_t g = {0};
    tj_parser_init(&ps);
    tj_parser_feed(&ps, stream, n, collect, &g);
    CHECK(ps.stats.bad_crc == 1);
    CHECK(ps.stats.bad_length == 1);
    CHECK(ps.stats.unknown_id == 1);
    CHECK(ps.stats.bad_version == 1);
    CHECK(ps.stats.v1_frames == 1);
    CHECK(g.n == 1 && g.seq[0] == 3);
}

static void feed_hb(tj_parser *ps, got_t *g, uint16_t seq)
{
    uint8_t f[32], p[TJ_LEN_HEARTBEAT];
    tj_pack_heartbeat(p, 0, 0);
    size_t n = frame_of(f, TJ_MSG_HEARTBEAT, seq, p, TJ_LEN_HEARTBEAT);
    tj_parser_feed(ps, f, n, collect, g);
}

static void feed_hello(tj_parser *ps, got_t *g, uint16_t seq, uint32_t session)
{
    uint8_t f[32], p[TJ_LEN_HELLO];
    tj_hello h = {2, TJ_ROLE_HOST, session};
    tj_pack_hello(p, &h);
    size_t n = frame_of(f, TJ_MSG_HELLO, seq, p, TJ_LEN_HELLO);
    tj_parser_feed(ps, f, n, collect, g);
}

static void test_sequence_rules(void)
{
    tj_parser ps;
    got_t g = {0};
    tj_parser_init(&ps);
    feed_hb(&ps, &g, 65534); /* anchors */
    feed_hb(&ps, &g, 65534); /* duplicate */
    feed_hb(&ps, &g, 65535);
    feed_hb(&ps, &g, 2);     /* wraps; gap of 2 */
    feed_hb(&ps, &g, 1);     /* stale */
    CHECK(g.n == 3);
    CHECK(ps.stats.seq_duplicates == 1 && ps.stats.seq_gaps == 1 &&
          ps.stats.lost_frames == 2 && ps.stats.seq_stale == 1);
    /* three stale frames numbered one after another re-anchor the id at the third */
    feed_hb(&ps, &g, 100 + 40000);
    feed_hb(&ps, &g, 101 + 40000);
    CHECK(g.n == 3 && ps.stats.seq_stale == 3);
    feed_hb(&ps, &g, 102 + 40000);
    CHECK(g.n == 4 && ps.stats.seq_resyncs == 1);
    feed_hb(&ps, &g, 103 + 40000);
    CHECK(g.n == 5 && ps.stats.seq_gaps == 1);
    /* a HELLO of a new session forgets every number; of the same session it does not */
    feed_hello(&ps, &g, 0, 77);
    CHECK(ps.stats.sessions == 1 && g.n == 6);
    feed_hb(&ps, &g, 5);
    CHECK(g.n == 7);
    feed_hello(&ps, &g, 1, 77);
    CHECK(ps.stats.sessions == 1 && g.n == 8);
    feed_hb(&ps, &g, 5);
    CHECK(g.n == 8 && ps.stats.seq_duplicates == 2);
    /* a reset forgets numbers, keeps counters */
    tj_parser_reset(&ps);
    feed_hb(&ps, &g, 5);
    CHECK(g.n == 9 && ps.stats.seq_duplicates == 2);
}

/* ------------------------------------------------------------------ board */
typedef struct {
    tj_board b;
    host_t host;
    tj_sequencer tx;
    tj_sensors s;
} rig_t;

static void rig_init(rig_t *r, uint16_t stop_counts)
{
    memset(r, 0, sizeof *r);
    tj_parser_init(&r->host.parser);
    tj_board_params prm = {0xC0FFEEu, 13500, 1000, stop_counts, {2048, 2048, 2048}, 0, 0, 0};
    tj_board_init(&r->b, &prm, host_write, &r->host);
    for (int k = 0; k < 3; k++) {
        r->s.hall[k] = 2048;
    }
    r->s.bus_mv = 13400;
    tj_board_boot(&r->b, &r->s);
}

static void rig_send(rig_t *r, uint8_t id, const uint8_t *p, uint8_t n)
{
    uint8_t f[TJ_MAX_FRAME];
    size_t len = tj_sequencer_frame(&r->tx, f, id, p, n);
    tj_board_receive(&r->b, f, len);
}

static void rig_command(rig_t *r, int16_t mv, uint8_t mask)
{
    tj_coil_command c = {mask, 0, {mv, (int16_t)-mv, mv}};
    uint8_t p[TJ_LEN_COIL_COMMAND];
    rig_send(r, TJ_MSG_COIL_COMMAND, p, tj_pack_coil(p, &c));
}

static void rig_ticks(rig_t *r, int n, tj_drive *d)
{
    for (int i = 0; i < n; i++) {
        tj_board_tick(&r->b, &r->s, d);
    }
}

static tj_telemetry last_telemetry(const rig_t *r)
{
    tj_telemetry t;
    memset(&t, 0, sizeof t);
    int i = last_of(&r->host.got, TJ_MSG_TELEMETRY);
    if (i >= 0) {
        tj_unpack_telemetry(r->host.got.payload[i], &t);
    }
    return t;
}

static void test_board_boot_hello_config(void)
{
    static rig_t r;
    rig_init(&r, 0);
    got_t *g = &r.host.got;
    CHECK(g->n == 3 && g->id[0] == TJ_MSG_HELLO && g->id[1] == TJ_MSG_TELEMETRY &&
          g->id[2] == TJ_MSG_HEARTBEAT);
    tj_hello h;
    tj_unpack_hello(g->payload[0], &h);
    CHECK(h.version == 2 && h.role == TJ_ROLE_BOARD && h.session == 0xC0FFEEu);
    tj_hello host = {2, TJ_ROLE_HOST, 1234};
    uint8_t p[16];
    rig_send(&r, TJ_MSG_HELLO, p, tj_pack_hello(p, &host));
    CHECK(count_id(g, TJ_MSG_HELLO) == 2 && r.b.counters.hellos == 1);
    /* 100 Hz by default: 10 telemetry frames in 100 ms after the one of time 0 */
    rig_ticks(&r, 100, NULL);
    CHECK(count_id(g, TJ_MSG_TELEMETRY) == 11);
    CHECK(count_id(g, TJ_MSG_HEARTBEAT) == 2);
    tj_telemetry t = last_telemetry(&r);
    CHECK(t.t_us == 100000u && t.bus_mv == 13400 && t.hall[0] == 2048);
    CHECK((t.status & TJ_STATUS_CONFIGURED) == 0);
    /* CONFIG at 1 kHz, ground truth and lockstep asked: acknowledged without both */
    tj_config c = {1000, 50, 12000, 5000, TJ_CONFIG_GROUND_TRUTH | TJ_CONFIG_LOCKSTEP};
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    int a = last_of(g, TJ_MSG_CONFIG_ACK);
    CHECK(a >= 0);
    tj_config ack;
    tj_unpack_config(g->payload[a], &ack);
    CHECK(ack.telemetry_hz == 1000 && ack.watchdog_ms == 50 && ack.max_mv == 12000 &&
          ack.max_ma == 5000 && ack.flags == 0);
    int before = count_id(g, TJ_MSG_TELEMETRY);
    rig_ticks(&r, 20, NULL);
    CHECK(count_id(g, TJ_MSG_TELEMETRY) - before == 20);
    CHECK(last_telemetry(&r).status & TJ_STATUS_CONFIGURED);
    /* a CONFIG out of range is rejected with ERROR 4, the old one stays */
    tj_config bad = {5, 50, 12000, 5000, 0};
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &bad));
    int e = last_of(g, TJ_MSG_ERROR);
    CHECK(e >= 0 && g->payload[e][0] == TJ_ERR_CONFIG_REJECTED);
    CHECK(r.b.config.telemetry_hz == 1000 && r.b.counters.configs_rejected == 1);
    CHECK(tj_config_problems(&bad) == 1u);
    tj_config bad2 = {100, 1001, 40000, 40000, 0};
    CHECK(tj_config_problems(&bad2) == (2u | 4u | 8u));
}

static void test_board_command_limits_watchdog(void)
{
    static rig_t r;
    rig_init(&r, 0);
    got_t *g = &r.host.got;
    tj_drive d;
    uint8_t p[16];
    tj_config c = {1000, 100, 12000, 5000, 0};
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    rig_command(&r, 6000, 0x7);
    rig_ticks(&r, 1, &d);
    CHECK(d.on_mask == 0x7 && d.mv[0] == 6000 && d.mv[1] == -6000);
    CHECK(last_telemetry(&r).status & TJ_STATUS_COILS_ENABLED);
    /* saturated to max_voltage (12 V), flagged once */
    rig_command(&r, 20000, 0x5);
    rig_ticks(&r, 1, &d);
    CHECK(d.on_mask == 0x5 && d.mv[0] == 12000 && d.mv[1] == 0 && d.mv[2] == 12000);
    CHECK(last_telemetry(&r).status & TJ_STATUS_VOLTAGE_LIMITED);
    rig_ticks(&r, 1, &d);
    CHECK(!(last_telemetry(&r).status & TJ_STATUS_VOLTAGE_LIMITED));
    CHECK(last_telemetry(&r).last_cmd_seq == 1);
    /* overcurrent: bridge 1 cut for the tick */
    r.s.current_ma[0] = 5001;
    rig_ticks(&r, 1, &d);
    CHECK(d.on_mask == 0x4 && d.mv[0] == 0);
    CHECK(last_telemetry(&r).status & TJ_STATUS_OVERCURRENT);
    CHECK(g->payload[last_of(g, TJ_MSG_ERROR)][0] == TJ_ERR_OVERCURRENT);
    r.s.current_ma[0] = 0;
    rig_ticks(&r, 1, &d);
    CHECK(d.on_mask == 0x5);
    /* watchdog: silence since the last command (board time 1 ms); trip at 101 ms */
    uint64_t t_cmd = r.b.last_cmd_us;
    int ticks = 0;
    while (d.on_mask && ticks < 200) {
        rig_ticks(&r, 1, &d);
        ticks++;
    }
    CHECK(r.b.counters.trips == 1);
    CHECK(r.b.counters.last_trip_us - t_cmd == 100000u);
    tj_telemetry t = last_telemetry(&r);
    CHECK((t.status & TJ_STATUS_WATCHDOG) && !(t.status & TJ_STATUS_COILS_ENABLED));
    int e = last_of(g, TJ_MSG_ERROR);
    CHECK(g->payload[e][0] == TJ_ERR_WATCHDOG);
    /* heartbeats do not feed it; the next command re-arms it */
    rig_command(&r, 1000, 0x1);
    rig_ticks(&r, 1, &d);
    CHECK(d.on_mask == 0x1 && !(last_telemetry(&r).status & TJ_STATUS_WATCHDOG));
    /* a duplicate command (same number) is not applied */
    uint8_t f[TJ_MAX_FRAME];
    tj_coil_command cc = {0x7, 1, {3000, 3000, 3000}};
    tj_pack_coil(p, &cc);
    size_t len = tj_encode_frame(f, TJ_MSG_COIL_COMMAND, (uint16_t)(r.tx.next[1] - 1u), p, 8);
    uint32_t n_cmd = r.b.counters.commands;
    tj_board_receive(&r.b, f, len);
    CHECK(r.b.counters.commands == n_cmd && r.b.parser.stats.seq_duplicates == 1);
    /* a trip in a stall (nothing sent) re-armed by the first command after it: the next
     * telemetry still says WATCHDOG, with the coils on again */
    for (int i = 0; i < 150; i++) {
        tj_board_tick_begin(&r.b, &r.s, &d);
        tj_board_tick_end_silent(&r.b);
    }
    CHECK(r.b.counters.trips == 2 && !tj_board_coils_enabled(&r.b));
    rig_command(&r, 1000, 0x1);
    rig_ticks(&r, 1, &d);
    t = last_telemetry(&r);
    CHECK((t.status & TJ_STATUS_WATCHDOG) && (t.status & TJ_STATUS_COILS_ENABLED));
    rig_ticks(&r, 1, &d);
    CHECK(!(last_telemetry(&r).status & TJ_STATUS_WATCHDOG));
}

static void test_board_stop_and_rx_errors(void)
{
    static rig_t r;
    rig_init(&r, 391);
    got_t *g = &r.host.got;
    tj_drive d;
    rig_command(&r, 5000, 0x7);
    r.s.hall[1] = 2048 + 392; /* beyond the stop */
    r.s.hall[2] = 2048 - 391; /* at the stop */
    rig_ticks(&r, 1, &d);
    CHECK(d.on_mask == 0x5 && r.b.counters.stop_cuts == 1);
    /* a zero near the end of the turn: the difference wraps */
    tj_board_params prm = r.b.prm;
    CHECK(prm.stop_counts == 391);
    r.b.prm.hall_zero[0] = 4000;
    r.s.hall[0] = 100; /* 196 counts from 4000 across the wrap */
    r.s.hall[1] = 2048;
    rig_ticks(&r, 1, &d);
    CHECK(d.on_mask == 0x7);
    /* a corrupt frame: RX_ERRORS in the next telemetry, one ERROR 1 per 0.1 s */
    uint8_t f[TJ_MAX_FRAME], p[8] = {0};
    size_t len = tj_encode_frame(f, TJ_MSG_COIL_COMMAND, 100, p, 8);
    f[9] ^= 0x10;
    int errors = count_id(g, TJ_MSG_ERROR);
    tj_board_receive(&r.b, f, len);
    tj_board_receive(&r.b, f, len);
    CHECK(r.b.parser.stats.bad_crc == 2);
    CHECK(count_id(g, TJ_MSG_ERROR) == errors + 1);
    CHECK(g->payload[last_of(g, TJ_MSG_ERROR)][0] == TJ_ERR_BAD_CRC);
    rig_ticks(&r, 10, &d);
    CHECK(last_telemetry(&r).status & TJ_STATUS_RX_ERRORS);
    rig_command(&r, 5000, 0x7);
    rig_ticks(&r, 10, &d);
    CHECK(!(last_telemetry(&r).status & TJ_STATUS_RX_ERRORS));
    rig_ticks(&r, 100, &d);
    tj_board_receive(&r.b, f, len);
    CHECK(count_id(g, TJ_MSG_ERROR) >= errors + 2);
}

static void test_telemetry_grid(void)
{
    /* 300 Hz on 1 ms ticks: the first tick at or after each grid point, no drift */
    static rig_t r;
    rig_init(&r, 0);
    uint8_t p[16];
    tj_config c = {300, 100, 12000, 5000, 0};
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    int before = count_id(&r.host.got, TJ_MSG_TELEMETRY);
    rig_ticks(&r, 1000, NULL);
    CHECK(count_id(&r.host.got, TJ_MSG_TELEMETRY) - before == 300);
}

static int truths;

static void truth_hook(void *ctx, const tj_telemetry *t)
{
    tj_board *b = ctx;
    uint8_t p[TJ_LEN_GROUND_TRUTH] = {0};
    memcpy(p, &t->t_us, 4);
    truths++;
    if (b->config.flags & TJ_CONFIG_GROUND_TRUTH) {
        tj_board_send(b, TJ_MSG_GROUND_TRUTH, p, TJ_LEN_GROUND_TRUTH);
    }
}

static void test_ground_truth_and_split_tick(void)
{
    static rig_t r;
    rig_init(&r, 0);
    got_t *g = &r.host.got;
    uint8_t p[16];
    tj_config c = {1000, 100, 12000, 5000, TJ_CONFIG_GROUND_TRUTH};
    /* the fish (has_ground_truth 0) acknowledges none */
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    tj_config ack;
    tj_unpack_config(g->payload[last_of(g, TJ_MSG_CONFIG_ACK)], &ack);
    CHECK(ack.flags == 0);
    /* the emulator's board has it: acknowledged, one GROUND_TRUTH after each telemetry */
    r.b.prm.has_ground_truth = 1;
    tj_board_set_telemetry_hook(&r.b, truth_hook, &r.b);
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    tj_unpack_config(g->payload[last_of(g, TJ_MSG_CONFIG_ACK)], &ack);
    CHECK(ack.flags == TJ_CONFIG_GROUND_TRUTH);
    int tel = count_id(g, TJ_MSG_TELEMETRY), gt = count_id(g, TJ_MSG_GROUND_TRUTH);
    /* split tick: the limits see the sensors of begin, the telemetry those of end */
    tj_drive d;
    rig_command(&r, 3000, 0x7);
    tj_sensors before = r.s, after = r.s;
    before.current_ma[2] = 6000; /* over 5 A at the start of the tick */
    after.hall[0] = 1234;
    for (int i = 0; i < 5; i++) {
        tj_board_tick_begin(&r.b, &before, &d);
        tj_board_tick_end(&r.b, &after);
    }
    CHECK(d.on_mask == 0x3);
    CHECK(last_telemetry(&r).hall[0] == 1234);
    CHECK(count_id(g, TJ_MSG_TELEMETRY) - tel == 5 && count_id(g, TJ_MSG_GROUND_TRUTH) - gt == 5);
    CHECK(g->id[g->n - 1] == TJ_MSG_GROUND_TRUTH && g->id[g->n - 2] == TJ_MSG_TELEMETRY);
    CHECK(truths == 5);
    /* due exactly when the next end sends one; a silent end sends nothing, the next one
     * what fell due */
    int due = 0, sent = 0;
    for (int i = 0; i < 20; i++) {
        int before_n = count_id(g, TJ_MSG_TELEMETRY);
        due += tj_board_telemetry_due(&r.b);
        int d1 = tj_board_telemetry_due(&r.b);
        tj_board_tick_begin(&r.b, &r.s, &d);
        tj_board_tick_end(&r.b, &r.s);
        int got1 = count_id(g, TJ_MSG_TELEMETRY) - before_n;
        sent += got1;
        CHECK(d1 == got1);
    }
    CHECK(due == 20 && sent == 20);
    tel = count_id(g, TJ_MSG_TELEMETRY);
    for (int i = 0; i < 5; i++) {
        tj_board_tick_begin(&r.b, &r.s, &d);
        tj_board_tick_end_silent(&r.b);
    }
    CHECK(count_id(g, TJ_MSG_TELEMETRY) == tel);
    tj_board_tick_begin(&r.b, &r.s, &d);
    tj_board_tick_end(&r.b, &r.s);
    CHECK(count_id(g, TJ_MSG_TELEMETRY) == tel + 1);
}

/* Lockstep (the emulator's extension): board time moves on answers only, one period each. */
static void test_lockstep(void)
{
    static rig_t r;
    memset(&r, 0, sizeof r);
    tj_parser_init(&r.host.parser);
    tj_board_params prm = {7, 13500, 1000, 0, {2048, 2048, 2048}, 0, 1, 2};
    tj_board_init(&r.b, &prm, host_write, &r.host);
    for (int k = 0; k < 3; k++) {
        r.s.hall[k] = 2048;
    }
    tj_board_boot(&r.b, &r.s);
    got_t *g = &r.host.got;
    /* the HELLO and the telemetry of time 0, no heartbeat; then it waits */
    CHECK(g->n == 2 && g->id[0] == TJ_MSG_HELLO && g->id[1] == TJ_MSG_TELEMETRY);
    CHECK(r.b.waiting && tj_board_ticks_due(&r.b) == 0u);
    rig_command(&r, 0, 0); /* applied at once, no time passes */
    tj_board_resend(&r.b);
    tj_board_resend(&r.b);
    CHECK(r.b.t_us == 0u && r.b.counters.resends == 2 && count_id(g, TJ_MSG_TELEMETRY) == 3);
    CHECK(r.b.counters.commands == 1);
    /* a STEP naming another time: not applied */
    uint8_t p[TJ_MAX_PAYLOAD], f[2 * TJ_MAX_FRAME];
    tj_step st = {10000u, {0x7, 0, {4000, -4000, 20000}}};
    rig_send(&r, TJ_MSG_STEP, p, tj_pack_step(p, &st));
    CHECK(r.b.counters.stale_steps == 1 && tj_board_ticks_due(&r.b) == 0u);
    /* the answer to t = 0 and a coil command behind it in one chunk: the receive stops
     * after the STEP; the command waits until the period has run */
    st.t_us = 0u;
    size_t n1 = tj_sequencer_frame(&r.tx, f, TJ_MSG_STEP, p, tj_pack_step(p, &st));
    tj_coil_command off = {0, 0, {0, 0, 0}};
    size_t n2 = tj_sequencer_frame(&r.tx, f + n1, TJ_MSG_COIL_COMMAND, p, tj_pack_coil(p, &off));
    CHECK(tj_board_receive(&r.b, f, n1 + n2) == n1);
    CHECK(tj_board_ticks_due(&r.b) == 10u && !r.b.waiting);
    CHECK(tj_board_receive(&r.b, f + n1, n2) == 0u);
    tj_drive d;
    int on[10];
    for (int i = 0; i < 10; i++) {
        CHECK(tj_board_telemetry_due(&r.b) == (i == 9));
        tj_board_tick_begin(&r.b, &r.s, &d);
        on[i] = d.on_mask;
        tj_board_tick_end(&r.b, &r.s);
    }
    /* the previous command (off) for the 2 ticks of delay, then the STEP's, saturated */
    CHECK(on[0] == 0 && on[1] == 0 && on[2] == 0x7 && on[9] == 0x7 && d.mv[2] == 13500);
    CHECK(r.b.t_us == 10000u && r.b.waiting && r.b.counters.steps == 1);
    tj_telemetry t = last_telemetry(&r);
    CHECK(t.t_us == 10000u && (t.status & TJ_STATUS_VOLTAGE_LIMITED) &&
          (t.status & TJ_STATUS_COILS_ENABLED));
    CHECK(count_id(g, TJ_MSG_HEARTBEAT) == 1);
    CHECK(tj_board_receive(&r.b, f + n1, n2) == n2 && !tj_board_coils_enabled(&r.b));
    /* CONFIG: a period of no whole number of ticks (300 Hz) or shorter than the delay
     * (1 kHz) rejected; 50 Hz acknowledged as lockstep, and the waiting telemetry resent */
    tj_config c = {300, 100, 12000, 5000, 0};
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    c.telemetry_hz = 1000;
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    CHECK(r.b.counters.configs_rejected == 2 && count_id(g, TJ_MSG_CONFIG_ACK) == 0);
    c.telemetry_hz = 50;
    int tel = count_id(g, TJ_MSG_TELEMETRY);
    rig_send(&r, TJ_MSG_CONFIG, p, tj_pack_config(p, &c));
    tj_config ack;
    tj_unpack_config(g->payload[last_of(g, TJ_MSG_CONFIG_ACK)], &ack);
    CHECK(ack.flags == TJ_CONFIG_LOCKSTEP && count_id(g, TJ_MSG_TELEMETRY) == tel + 1);
    CHECK(last_telemetry(&r).t_us == 10000u && (last_telemetry(&r).status &
                                                 TJ_STATUS_CONFIGURED));
    st.t_us = 10000u;
    rig_send(&r, TJ_MSG_STEP, p, tj_pack_step(p, &st));
    CHECK(tj_board_ticks_due(&r.b) == 20u);
    /* the watchdog counts board time: a long wait for the answer trips nothing */
    rig_ticks(&r, 20, &d);
    for (int i = 0; i < 100; i++) {
        tj_board_resend(&r.b);
    }
    CHECK(r.b.t_us == 30000u && r.b.counters.trips == 0 && tj_board_coils_enabled(&r.b));
}

int main(void)
{
    test_crc();
    test_roundtrip_and_noise();
    test_rejections();
    test_sequence_rules();
    test_board_boot_hello_config();
    test_board_command_limits_watchdog();
    test_board_stop_and_rx_errors();
    test_telemetry_grid();
    test_ground_truth_and_split_tick();
    test_lockstep();
    printf("%d passed, %d failed\n", passed, failed);
    return failed != 0;
}
