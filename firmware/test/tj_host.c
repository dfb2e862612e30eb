/* Host-side glue of the firmware core for tests through ctypes (tests/test_firmware_*.py):
 * whole streams in, delivered frames and counters out, and the board driven tick by tick. */
#include <string.h>

#include "tj_board.h"
#include "tj_protocol.h"

typedef struct {
    uint8_t *out;
    size_t cap;
    size_t n;
    size_t frames;
} sink_t;

/* Each delivered frame as one length byte then its raw bytes. */
static void to_sink(void *ctx, const tj_frame *f)
{
    sink_t *s = ctx;
    size_t len = f->raw_len;
    if (s->n + 1u + len <= s->cap) {
        s->out[s->n] = (uint8_t)len;
        memcpy(s->out + s->n + 1u, f->raw, len);
        s->n += 1u + len;
    }
    s->frames++;
}

size_t tjh_parser_size(void)
{
    return sizeof(tj_parser);
}

void tjh_parser_init(tj_parser *p, uint8_t check_len)
{
    tj_parser_init(p);
    p->check_len = check_len;
}

/* Feed n bytes in chunks of `chunk`; the frames delivered go to out (see to_sink); returns
 * the bytes written to out. */
size_t tjh_parser_feed(tj_parser *p, const uint8_t *data, size_t n, size_t chunk, uint8_t *out,
                       size_t cap)
{
    sink_t s = {out, cap, 0, 0};
    if (chunk == 0) {
        chunk = n ? n : 1u;
    }
    for (size_t i = 0; i < n; i += chunk) {
        size_t k = n - i < chunk ? n - i : chunk;
        tj_parser_feed(p, data + i, k, to_sink, &s);
    }
    return s.n;
}

const tj_link_stats *tjh_parser_stats(const tj_parser *p)
{
    return &p->stats;
}

size_t tjh_encode_telemetry(const tj_telemetry *m, uint16_t seq, uint8_t *out)
{
    uint8_t p[TJ_MAX_PAYLOAD];
    return tj_encode_frame(out, TJ_MSG_TELEMETRY, seq, p, tj_pack_telemetry(p, m));
}

size_t tjh_encode_coil(const tj_coil_command *m, uint16_t seq, uint8_t *out)
{
    uint8_t p[TJ_MAX_PAYLOAD];
    return tj_encode_frame(out, TJ_MSG_COIL_COMMAND, seq, p, tj_pack_coil(p, m));
}

size_t tjh_encode_step(const tj_step *m, uint16_t seq, uint8_t *out)
{
    uint8_t p[TJ_MAX_PAYLOAD];
    return tj_encode_frame(out, TJ_MSG_STEP, seq, p, tj_pack_step(p, m));
}

size_t tjh_encode_config(const tj_config *m, uint8_t msg_id, uint16_t seq, uint8_t *out)
{
    uint8_t p[TJ_MAX_PAYLOAD];
    return tj_encode_frame(out, msg_id, seq, p, tj_pack_config(p, m));
}

size_t tjh_encode_hello(const tj_hello *m, uint16_t seq, uint8_t *out)
{
    uint8_t p[TJ_MAX_PAYLOAD];
    return tj_encode_frame(out, TJ_MSG_HELLO, seq, p, tj_pack_hello(p, m));
}

size_t tjh_encode_heartbeat(uint32_t t_us, uint8_t state, uint16_t seq, uint8_t *out)
{
    uint8_t p[TJ_MAX_PAYLOAD];
    return tj_encode_frame(out, TJ_MSG_HEARTBEAT, seq, p, tj_pack_heartbeat(p, t_us, state));
}

size_t tjh_encode_error(uint8_t code, uint16_t eseq, uint16_t count, uint16_t seq,
                        uint8_t *out)
{
    uint8_t p[TJ_MAX_PAYLOAD];
    return tj_encode_frame(out, TJ_MSG_ERROR, seq, p, tj_pack_error(p, code, eseq, count));
}

uint32_t tjh_crc32c(const uint8_t *data, size_t n)
{
    return tj_crc32c(data, n);
}

/* ------------------------------------------------------------------ the board, for the
 * emulator (tuna_sim/firmware_board.py): its size and the state ctypes reads */
size_t tjh_board_size(void)
{
    return sizeof(tj_board);
}

const tj_board_counters *tjh_board_counters(const tj_board *b)
{
    return &b->counters;
}

const tj_link_stats *tjh_board_stats(const tj_board *b)
{
    return &b->parser.stats;
}

const tj_config *tjh_board_config(const tj_board *b)
{
    return &b->config;
}

int tjh_board_configured(const tj_board *b)
{
    return b->configured;
}

uint64_t tjh_board_t_us(const tj_board *b)
{
    return b->t_us;
}

uint64_t tjh_board_last_cmd_us(const tj_board *b)
{
    return b->last_cmd_us;
}

uint16_t tjh_board_last_cmd_seq(const tj_board *b)
{
    return b->last_cmd_seq;
}

/* The board's configuration before any CONFIG (the emulator's --config defaults). */
void tjh_board_set_config(tj_board *b, const tj_config *c)
{
    b->config = *c;
}

/* The peer's HELLO session the parser follows; -1 before any. */
int64_t tjh_board_peer_session(const tj_board *b)
{
    return b->parser.seq.has_session ? (int64_t)b->parser.seq.session : -1;
}

/* 1 while the telemetry hook runs for a lockstep resend (the emulator sends the ground truth
 * again but logs nothing). */
int tjh_board_in_resend(const tj_board *b)
{
    return b->in_resend;
}

int tjh_board_waiting(const tj_board *b)
{
    return b->waiting;
}
