//! Rigid transforms as row-major 3×4 matrices [R | p]: the one representation the kinematic
//! model, the URDF reader, playback and the SIMD backend share (the model depends on no reader).

/// A rigid transform as a row-major 3×4 matrix [R | p].
pub type Transform = [[f64; 4]; 3];

/// The identity transform.
pub const IDENTITY: Transform = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
];

/// Trans(xyz) · Rz(yaw) · Ry(pitch) · Rx(roll) (URDF's fixed-axis roll, pitch, yaw).
pub fn origin(xyz: [f64; 3], rpy: [f64; 3]) -> Transform {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    [
        [
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            xyz[0],
        ],
        [
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            xyz[1],
        ],
        [-sp, cp * sr, cp * cr, xyz[2]],
    ]
}

/// A joint's motion: rotation about the unit `axis` by q, or translation along it by q when
/// `prismatic`.
pub fn motion(axis: [f64; 3], q: f64, prismatic: bool) -> Transform {
    let [x, y, z] = axis;
    if prismatic {
        return [
            [1.0, 0.0, 0.0, x * q],
            [0.0, 1.0, 0.0, y * q],
            [0.0, 0.0, 1.0, z * q],
        ];
    }
    let (s, c) = q.sin_cos();
    let v = 1.0 - c;
    [
        [c + x * x * v, x * y * v - z * s, x * z * v + y * s, 0.0],
        [y * x * v + z * s, c + y * y * v, y * z * v - x * s, 0.0],
        [z * x * v - y * s, z * y * v + x * s, c + z * z * v, 0.0],
    ]
}

/// a · b for rigid transforms.
pub fn compose(a: &Transform, b: &Transform) -> Transform {
    let mut r = [[0.0; 4]; 3];
    for i in 0..3 {
        for k in 0..4 {
            let mut s = if k == 3 { a[i][3] } else { 0.0 };
            for m in 0..3 {
                s += a[i][m] * b[m][k];
            }
            r[i][k] = s;
        }
    }
    r
}
