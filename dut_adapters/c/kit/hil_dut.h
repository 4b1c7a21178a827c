/*
 * hil_dut.h -- the C DUT kit of pcds-hil: the firmware ABI and the kit's API.
 *
 * Two parts, one header:
 *
 *  1. The firmware ABI (fw_*): what a firmware implements.  The same four
 *     functions serve a firmware linked into an executable with the kit
 *     (libhil_dut.a provides main()) and a firmware built as a shared library
 *     for the Python host (python -m dut_adapters.launch.sharedlib --library libfw.so).
 *     A shared library needs only this part of the header, not the kit.
 *
 *  2. The kit (hil_*): the DUT side of the run protocol of docs/dut.md --
 *     bus (python-can's udp_multicast wire or SocketCAN), E2E CRC and rolling
 *     counters, heartbeat and state machine, StepEcho, frame counts,
 *     watchdog, report file -- so that a firmware only computes commands.
 *
 * Plain C11, libc and libm only.  Units: SI, except where a suffix says
 * otherwise (_mV, _rpm).  docs/c_dut_kit.md describes the kit,
 * docs/dut.md the wire contract it implements.
 */
#ifndef HIL_DUT_H
#define HIL_DUT_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ======================================================================
 * 1. Firmware ABI (version 1)
 *
 * Calling sequence, all from one thread:
 *   fw_init(&config)            once, before anything else
 *   fw_on_sensors(&sensors)     optional; for every good PlantAnalog / PlantMotion
 *   fw_step(&inputs, &outputs)  once per ForceSetpoint (the step is complete)
 *
 * The structs are plain C with natural alignment (x86-64 / AArch64 SysV);
 * their layout is part of the ABI and is checked by tests/test_sharedlib_dut.py
 * against the ctypes mirror in dut_adapters/launch/sharedlib.py.  New fields are only
 * ever appended, with a new HIL_FW_ABI_VERSION.
 * ====================================================================== */

#define HIL_FW_ABI_VERSION 1u

/** What the firmware is told once, before the first step. */
typedef struct fw_config {
    uint32_t abi_version;      /**< HIL_FW_ABI_VERSION of the caller */
    uint32_t reserved0;        /**< 0 */
    double period_s;           /**< control period (HIL_PERIOD_S, --period-s), s */
    const char *run_dir;       /**< the run directory (HIL_RUN_DIR) or NULL */
    int32_t argc;              /**< the firmware's own arguments: argv[0] is the program, */
    int32_t reserved1;         /**<   the rest is what followed "--" (kit) or --fw-arg (host) */
    char *const *argv;
} fw_config;

/** The wire values of one step, as the DBC scales them (docs/dut.md sections 3-4). */
typedef struct fw_inputs {
    uint64_t step;             /**< step number, unwrapped (counts on past 65535) */
    double t_s;                /**< step * period_s */
    double force_ref_N;        /**< ForceSetpoint.ForceRef */
    double p1_mV;              /**< PlantAnalog.P1Voltage: rodless-chamber pressure sensor */
    double p2_mV;              /**< PlantAnalog.P2Voltage: rod-chamber pressure sensor */
    double tank_mV;            /**< PlantAnalog.TankVoltage: tank pressure sensor */
    double xL_mV;              /**< PlantMotion.LoadPosVoltage: loading-cylinder position sensor */
    double motor_speed_rpm;    /**< PlantMotion.MotorSpeed: drive encoder */
    int32_t fresh;             /**< 1: the sensor frames belong to this step; 0: older ones were used */
    int32_t reserved0;
} fw_inputs;

/** The three command voltages of one step.  The runtime saturates them to +-10 V
 *  (NaN becomes 0 V) and puts them on the wire at 2 mV resolution. */
typedef struct fw_outputs {
    double drive_V;            /**< servo drive; positive pumps chamber 2 -> chamber 1 (force up) */
    double valve1_V;           /**< bypass valve of chamber 1: positive supplies it, negative drains it */
    double valve2_V;           /**< bypass valve of chamber 2: positive supplies it, negative drains it */
} fw_outputs;

#define FW_SENSORS_ANALOG 1u   /**< fw_sensors.which: a PlantAnalog just arrived */
#define FW_SENSORS_MOTION 2u   /**< fw_sensors.which: a PlantMotion just arrived */

/** The newest sensor values, handed to fw_on_sensors as each sensor frame arrives. */
typedef struct fw_sensors {
    uint32_t which;            /**< FW_SENSORS_ANALOG or FW_SENSORS_MOTION */
    uint32_t counter;          /**< the frame's E2E counter (= its step mod 16) */
    double p1_mV;              /**< newest PlantAnalog values (NaN before the first one) */
    double p2_mV;
    double tank_mV;
    double xL_mV;              /**< newest PlantMotion values (NaN before the first one) */
    double motor_speed_rpm;
} fw_sensors;

/** Required.  0 = ready; anything else is a configuration error (the DUT exits 2). */
int fw_init(const fw_config *config);

/** Required.  Fill *outputs; 0 = ok.  Non-zero is a firmware fault: the runtime
 *  enters state fault (FaultCode internal) and answers with 0 V from then on. */
int fw_step(const fw_inputs *inputs, fw_outputs *outputs);

/** Optional.  Called for every good sensor frame, before its step's fw_step. */
void fw_on_sensors(const fw_sensors *sensors);

/** Optional.  The firmware's name for the report (default "c-firmware"). */
const char *fw_name(void);

/** Optional.  The firmware's version for the report ("version"; tables, report header, history). */
const char *fw_version(void);

/* ======================================================================
 * 2. The kit
 * ====================================================================== */

#define HIL_KIT_VERSION "1.0"

/** Run the whole DUT process: options from argv and HIL_* environment, bus,
 *  protocol, report.  The kit's weak main() calls it; a firmware with its own
 *  main() may call it too.  Returns the exit code (docs/dut.md; HIL_EXIT_* in the
 *  generated hil_options.h): 0 finished / safe stop / SIGTERM, 2 configuration
 *  error, 3 plant never heard or silent, 4 internal error. */
int hil_dut_main(int argc, char **argv);

/* ---- E2E protection (docs/dut.md section 5) ---------------------------- */

/** CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over data id (2 bytes,
 *  little endian) then data[1..len-1]: the value of byte 0. */
uint8_t hil_e2e_crc(uint16_t data_id, const uint8_t *data, size_t len);

/** CRC-8/SAE-J1850 of plain bytes (check value: "123456789" -> 0x4B). */
uint8_t hil_crc8_sae_j1850(const uint8_t *data, size_t len);

/* ---- the bus --------------------------------------------------------- */

#define HIL_FRAME_EXTENDED 0x01u
#define HIL_FRAME_REMOTE   0x02u
#define HIL_FRAME_ERROR    0x04u
#define HIL_FRAME_FD       0x08u
#define HIL_FRAME_BRS      0x10u
#define HIL_FRAME_ESI      0x20u

/** One CAN frame as the kit sees it on either wire. */
typedef struct hil_frame {
    uint32_t id;               /**< 11- or 29-bit identifier */
    uint8_t flags;             /**< HIL_FRAME_* */
    uint8_t len;               /**< bytes in data (0..8, 0..64 for FD) */
    uint8_t data[64];
} hil_frame;

typedef enum hil_bus_kind { HIL_BUS_UDP_MULTICAST = 1, HIL_BUS_SOCKETCAN = 2 } hil_bus_kind;

typedef struct hil_bus_config {
    hil_bus_kind kind;
    char channel[64];          /**< ff11::... group, or vcan0 / can0 */
    uint16_t port;             /**< UDP port (udp_multicast) */
    int hop_limit;             /**< IPV6_MULTICAST_HOPS, 1 as python-can */
} hil_bus_config;

typedef struct hil_bus {
    hil_bus_config config;
    int fd;
    char tag[48];              /**< udp_multicast: the sender tag in "channel" that marks our own echoes */
    uint64_t own_echo;         /**< own frames the wire delivered back, dropped */
    uint64_t undecodable;      /**< datagrams python-can would refuse, dropped */
    uint64_t send_errors;
    uint8_t dest[32];          /**< struct sockaddr_in6 of the group (udp_multicast) */
} hil_bus;

/** The bus from HIL_CAN_INTERFACE / HIL_CAN_CHANNEL / HIL_CAN_PORT (falling back to
 *  python-can's CAN_INTERFACE / CAN_CHANNEL / CAN_CONFIG "port").  0 = ok; otherwise
 *  a message naming the variable is written to err. */
int hil_bus_config_from_env(hil_bus_config *config, char *err, size_t err_len);

/** Open the bus; 0 = ok, else a message in err. */
int hil_bus_open(hil_bus *bus, const hil_bus_config *config, const char *node, char *err, size_t err_len);

/** Send one frame; 0 = ok (failures are also counted in send_errors). */
int hil_bus_send(hil_bus *bus, const hil_frame *frame);

/** One foreign frame waiting now: 1 = *frame filled, 0 = none (never blocks).
 *  Own echoes and undecodable datagrams are counted and skipped. */
int hil_bus_recv(hil_bus *bus, hil_frame *frame);

/** Wait until a frame may be waiting or timeout_s passed: 1 readable, 0 timeout. */
int hil_bus_wait(hil_bus *bus, double timeout_s);

/** Close; safe to call twice. */
void hil_bus_close(hil_bus *bus);

/** "udp_multicast:GROUP:PORT" or "socketcan:CHANNEL". */
void hil_bus_describe(const hil_bus_config *config, char *out, size_t out_len);

/* ---- udp_multicast datagrams (python-can's msgpack map) -------------- */

/** The datagram python-can's pack_message would make for this frame, with
 *  "channel" = tag.  Returns its length, 0 if out_len is too small. */
size_t hil_udp_pack(const hil_frame *frame, const char *tag, double timestamp, uint8_t *out, size_t out_len);

/** Parse and validate a datagram as python-can's receiver does (msgpack map,
 *  can.Message(check=True)).  1 = ok, 0 = python-can would refuse it.
 *  channel (may be NULL) receives the "channel" string ("" when absent or not a string). */
int hil_udp_unpack(const uint8_t *buf, size_t len, hil_frame *frame, char *channel, size_t channel_len);

#ifdef __cplusplus
}
#endif

#endif /* HIL_DUT_H */
