/* rigtwin controller image: one controller and its model as data a device loads at run time.
 *
 * The image is what `rigtwin deploy` uploads over the protocol's parameter upload (kind 1,
 * docs/protocol.md 7.6); its layout is docs/deploy.md "The controller image" (pipeline/control/image.py
 * writes it). rt_image_load() checks everything before anything is used — length, CRC-32, magic,
 * version, plant, sample period, every record's bounds, that each field the controller needs is
 * present with the count its dimensions give, that every index is in range and every number finite,
 * and that the workspace fits — and fills the kernels' structs (rt_control.h) pointing into the image
 * object's own arenas (the values are copied out of the blob; it can be freed). A device keeps two
 * rt_image objects, loads into the idle one and switches only when the load returned RT_IMAGE_OK:
 * a failed or interrupted upload never touches the controller that runs.
 *
 * Portable C99, no allocation, no libc beyond memcpy/memset/memcmp/strlen.
 */
#ifndef RT_IMAGE_H
#define RT_IMAGE_H

#include <stddef.h>

#include "rt_control.h"

#ifndef RT_IMAGE_MAX_REALS
#define RT_IMAGE_MAX_REALS 6144 /* table values (24 KiB as float32; the nnss MPC takes 4.6k) */
#endif
#ifndef RT_IMAGE_MAX_INTS
#define RT_IMAGE_MAX_INTS 128
#endif
#ifndef RT_IMAGE_MAX_WIDE
#define RT_IMAGE_MAX_WIDE 1024 /* the polynomial controllers' double tables (8 KiB) */
#endif
#ifndef RT_IMAGE_WORK_REALS
#define RT_IMAGE_WORK_REALS 6144 /* the kernels' workspace (the nnss MPC takes 4.3k) */
#endif
#define RT_IMAGE_MAX_RECORDS 96
#define RT_IMAGE_VERSION 3
#define RT_IMAGE_HEADER 68

enum { RT_CTRL_POLYNOMIAL = 1, RT_CTRL_LQI = 2, RT_CTRL_MPC = 3 };
enum { RT_IMG_MODEL_NONE = 0, RT_IMG_MODEL_MLP = 1, RT_IMG_MODEL_CE150 = 2 };
enum { RT_IMAGE_FORCED = 1 }; /* flags: uploaded past the acceptance thresholds (--force) */

/* rt_image_load's results; RT_IMAGE_OK is 0 */
enum {
    RT_IMAGE_OK = 0,
    RT_IMAGE_E_LENGTH = 1,     /* shorter than header + CRC, or a record runs past the end */
    RT_IMAGE_E_CRC = 2,        /* the trailing CRC-32 does not match */
    RT_IMAGE_E_MAGIC = 3,      /* not "RTCI" */
    RT_IMAGE_E_VERSION = 4,    /* another image format version */
    RT_IMAGE_E_PLANT = 5,      /* built for another plant */
    RT_IMAGE_E_TS = 6,         /* built for another sample period */
    RT_IMAGE_E_KIND = 7,       /* unknown controller or model */
    RT_IMAGE_E_RECORD = 8,     /* a malformed record: bad type, duplicate or empty name */
    RT_IMAGE_E_MISSING = 9,    /* a field the controller needs is absent (bad_field names it) */
    RT_IMAGE_E_COUNT = 10,     /* a field's count differs from what the dimensions give */
    RT_IMAGE_E_RANGE = 11,     /* a dimension or an index out of range, a value not finite */
    RT_IMAGE_E_CAPACITY = 12   /* more values or workspace than this build holds */
};

typedef struct {
    int controller, model;
    unsigned long ts_us, flags;
    char plant[17];
    unsigned char digest[32];    /* sha256 of the records, as the host computed it */
    char bad_field[40];          /* the field a failed load stopped at ("" when none) */
    rt_mlp mlp;
    rt_ce150 gray;
    rt_model base, delayed;
    rt_poly poly;
    rt_lqi lqi;
    rt_ddp_settings ddp;
    rt_mpc mpc;
    rt_ekf_noise noise;
    const rt_real *x_start, *p0_var;
    int n_ekf, ny, nu;
    rt_poly_state poly_state;
    rt_lqi_loop lqi_loop;
    rt_mpc_loop mpc_loop;
    size_t n_reals, n_ints, n_wides, work_reals;
    rt_real reals[RT_IMAGE_MAX_REALS];
    int ints[RT_IMAGE_MAX_INTS];
    rt_wide wides[RT_IMAGE_MAX_WIDE];
    rt_real work[RT_IMAGE_WORK_REALS];
} rt_image;

/* CRC-32/ISO-HDLC (docs/protocol.md 3.2) */
unsigned long rt_crc32(const unsigned char *p, size_t n);
/* Check and load the n bytes at data into img (header comment). plant: the device's plant name, ts_us its
 * sample period. On failure img holds no usable controller and img->bad_field names the field. */
int rt_image_load(rt_image *img, const unsigned char *data, size_t n, const char *plant, unsigned long ts_us);
const char *rt_image_bad_field(const rt_image *img); /* the field a failed load stopped at */
void rt_image_dims(const rt_image *img, int *ny, int *nu);
/* what a loaded image takes of this build's arenas: table reals, ints, workspace reals */
void rt_image_usage(const rt_image *img, size_t *reals, size_t *ints, size_t *work);
size_t rt_image_size(void); /* sizeof(rt_image): for a host that allocates it */
/* The loaded controller from its start (the EKF at its start state) */
void rt_image_reset(rt_image *img);
/* One sample: measured outputs y (img->ny), references ref (img->ny) -> inputs u (img->nu); 0 = ok */
int rt_image_step(rt_image *img, const rt_real *y, const rt_real *ref, rt_real *u);
/* `steps` samples from reset over the rows of Y and REF into U (test vectors) */
int rt_image_run(rt_image *img, int steps, const rt_real *Y, const rt_real *REF, rt_real *U);

#endif
