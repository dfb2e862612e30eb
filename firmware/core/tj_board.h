/*
 * Board logic of the tuna H-bridge board, portable C11 (no allocation, no I/O): the protocol's
 * board side (docs/protocol.md, as src/tuna_sim/tuna_sim/board.py behaves in real time).
 *
 * The board layer calls, in this order:
 *   tj_board_init()                      once, with the board's parameters and a writer
 *   tj_board_boot(sensors)               at board time 0: HELLO, telemetry 0, heartbeat
 *   every tick (1 ms of board time):
 *     tj_board_receive(bytes)            what the UART received since the last tick
 *     tj_board_tick(sensors, &drive)     watchdog, limits, the bridges' drive, then the
 *                                        frames due at the new board time
 *
 * Behaviour (all on board time, integer microseconds):
 *   - coil command (or STEP, taken as a command: this board runs on real time): per joint mV
 *     saturated to min(max_voltage, bus voltage) (status VOLTAGE_LIMITED), enable, drive
 *     mode, applied from the next tick;
 *   - watchdog: no command for watchdog_ms while a coil is enabled -> every coil off,
 *     status WATCHDOG, one ERROR 5; the next command re-arms it;
 *   - overcurrent: |i_k| > max_current -> bridge k off for that tick, status OVERCURRENT,
 *     ERROR 6 (at most one per 0.1 s);
 *   - mechanical stop (board parameter, not on the wire): a joint whose Hall count is more than
 *     stop_counts from its zero -> that bridge off for that tick (counted, stop_cuts);
 *   - CONFIG -> CONFIG_ACK with what is in force (no ground truth, real time) or ERROR 4;
 *   - telemetry on the grid of the telemetry period from board time 0, heartbeats at 10 Hz;
 *   - corrupt frames: status RX_ERRORS and an ERROR per kind at most every 0.1 s.
 *
 * Lockstep (prm.lockstep, an emulator extension: the fish's board runs on real time, prm
 * lockstep 0, and acknowledges real time): board time advances only on the host's answers
 * (docs/protocol.md, Lockstep). After the telemetry of board time t_k the board waits; a
 * STEP naming t_k starts a step of one telemetry period (1/telemetry_hz, a whole number of
 * ticks): the board layer runs its ticks (tj_board_ticks_due), the previous command held for
 * prm.command_delay_ticks, then the STEP's command applied as a COIL_COMMAND, and the last
 * tick's end sends the telemetry of t_{k+1}. A STEP naming another time is counted
 * (stale_steps) and not applied; a COIL_COMMAND is applied at once without advancing; a
 * CONFIG is acknowledged with flag LOCKSTEP and resends the waiting telemetry; so does
 * tj_board_resend (the emulator's wall-time timeout). While a step runs, tj_board_receive
 * takes no byte: the frames behind a STEP are handled at the board time after it.
 */
#ifndef TJ_BOARD_H
#define TJ_BOARD_H

#include "tj_protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

#define TJ_HEARTBEAT_PERIOD_US 100000u
#define TJ_ERROR_HOLDOFF_US 100000u
#define TJ_HALL_COUNTS 4096u

/* Defaults before a CONFIG (protocol.py Config; max voltage = the bus voltage) */
#define TJ_DEFAULT_TELEMETRY_HZ 100u
#define TJ_DEFAULT_WATCHDOG_MS 100u
#define TJ_DEFAULT_MAX_MA 12000u

typedef struct {
    uint16_t hall[TJ_N_JOINTS];      /* 12-bit counts */
    int16_t gyro[3];                 /* MPU6050 raw */
    int16_t accel[3];
    int16_t current_ma[TJ_N_JOINTS]; /* coil currents, mA */
    uint16_t bus_mv;                 /* measured supply, mV */
} tj_sensors;

typedef struct {
    int16_t mv[TJ_N_JOINTS]; /* bridge voltage for this tick, mV (0 when off) */
    uint8_t on_mask;         /* bit k: bridge k drives (off: every switch open) */
    uint8_t drive_mode;      /* 0 cruise (one coil), 1 burst (both coils) */
} tj_drive;

typedef struct {
    uint32_t session;                  /* drawn at boot */
    uint16_t bus_mv;                   /* nominal supply: the voltage limit's ceiling */
    uint16_t tick_us;                  /* board tick, 1000 */
    uint16_t stop_counts;              /* 0: no stop limit */
    uint16_t hall_zero[TJ_N_JOINTS];   /* counts of the straight joints */
    uint8_t has_ground_truth;          /* 0 on the fish; the emulator's ground truth frames */
    uint8_t lockstep;                  /* 0 on the fish; 1: the emulator's lockstep */
    uint16_t command_delay_ticks;      /* lockstep: ticks the previous command is held */
} tj_board_params;

typedef struct {
    uint32_t commands;
    uint32_t voltage_limited;
    uint32_t overcurrent_ticks;
    uint32_t stop_cuts;
    uint32_t configs;
    uint32_t configs_rejected;
    uint32_t telemetry_sent;
    uint32_t trips;
    uint32_t hellos;
    uint64_t last_trip_cmd_us; /* board time of the last command before the last trip */
    uint64_t last_trip_us;
    uint32_t tx_bytes;
    uint32_t steps;       /* lockstep: answers taken (periods run) */
    uint32_t resends;     /* lockstep: the waiting telemetry sent again */
    uint32_t stale_steps; /* lockstep: STEPs naming another time (not applied) */
} tj_board_counters;

typedef void (*tj_write_fn)(void *ctx, const uint8_t *data, size_t n);
/* Called right after each TELEMETRY frame is written (the emulator sends its GROUND_TRUTH
 * there with tj_board_send when the configuration asks for it). */
typedef void (*tj_telemetry_fn)(void *ctx, const tj_telemetry *t);

typedef struct {
    tj_board_params prm;
    tj_write_fn write;
    void *write_ctx;
    tj_telemetry_fn on_telemetry;
    void *telemetry_ctx;
    tj_parser parser;
    tj_sequencer seq;
    tj_config config;
    uint8_t configured;
    uint64_t t_us;
    tj_sensors sensors;
    int16_t cmd_mv[TJ_N_JOINTS];
    uint8_t enable_mask;
    uint8_t drive_mode;
    uint8_t has_cmd;
    uint64_t last_cmd_us;
    uint16_t last_cmd_seq;
    uint8_t tripped;
    uint16_t status_sticky;
    uint64_t next_telemetry_k;
    uint64_t next_heartbeat_us;
    uint8_t error_sent[8];
    uint64_t error_t[8];
    uint32_t rx_seen[8];
    tj_drive drive;            /* of the last tick */
    tj_board_counters counters;
    /* lockstep */
    uint8_t waiting;             /* `pending` was sent and its STEP not yet taken */
    uint8_t in_resend;           /* 1 while the telemetry hook runs for a resend */
    tj_telemetry pending;
    uint32_t step_ticks_left;    /* ticks of the running step still to run (0: none) */
    uint32_t step_ticks_done;
    uint8_t step_applied;        /* the STEP's command is in force */
    uint16_t step_seq;
    tj_coil_command step_cmd;
} tj_board;

void tj_board_init(tj_board *b, const tj_board_params *prm, tj_write_fn write, void *ctx);
void tj_board_boot(tj_board *b, const tj_sensors *s);
/* Returns the bytes taken: all of them, but in lockstep none after a STEP that started a
 * step (run its ticks, then hand the rest again). */
size_t tj_board_receive(tj_board *b, const uint8_t *data, size_t n);
void tj_board_tick(tj_board *b, const tj_sensors *s, tj_drive *out);
/* The tick in two halves, for a plant stepped in between (the emulator): begin takes the
 * sensors the limits act on (the coil currents at the tick's start) and gives the drive;
 * end advances board time by one tick and sends what is due with the sensors after the
 * step. tj_board_tick(s) is begin(s) then end(s). */
void tj_board_tick_begin(tj_board *b, const tj_sensors *s, tj_drive *out);
void tj_board_tick_end(tj_board *b, const tj_sensors *s);
void tj_board_set_telemetry_hook(tj_board *b, tj_telemetry_fn fn, void *ctx);
/* 1 if tj_board_tick_end will send a telemetry (the emulator samples its sensors then only;
 * in lockstep: the last tick of a step). */
int tj_board_telemetry_due(const tj_board *b);
/* End a tick without sending anything: board time goes on (the emulator's frozen firmware,
 * whose watchdog still counts); what fell due is sent at the next tj_board_tick_end. */
void tj_board_tick_end_silent(tj_board *b);
/* Lockstep: the ticks of one telemetry period of c, 0 if that is no whole number of ticks
 * or shorter than the command delay (a lockstep board rejects such a CONFIG). */
uint32_t tj_board_period_ticks(const tj_board *b, const tj_config *c);
/* Lockstep: the ticks of the running step still to run (0: waiting or real time). */
uint32_t tj_board_ticks_due(const tj_board *b);
/* Lockstep: send the waiting telemetry again (new sequence number, the status of now, the
 * same sample; the hook runs with in_resend set). Nothing if none is waiting. */
void tj_board_resend(tj_board *b);
/* A frame of the board's own numbering (GROUND_TRUTH from the telemetry hook). */
void tj_board_send(tj_board *b, uint8_t msg_id, const uint8_t *payload, uint8_t n);
uint16_t tj_board_status(const tj_board *b);
int tj_board_coils_enabled(const tj_board *b);
/* 0 if the board takes cfg; else the reason as a bit set (1 rate, 2 watchdog, 4 voltage,
 * 8 current). */
unsigned tj_config_problems(const tj_config *cfg);

#ifdef __cplusplus
}
#endif
#endif
