//! Ground-floor 3-vector math on `[f64; 3]` (metres, the frame of whoever holds the vectors),
//! written once and used by every layer: the mocap features, the kinematics, the §6 and §10
//! terms and their adjoints.

/// A 3-vector.
pub type Vec3 = [f64; 3];

/// `a + b`.
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a − b`.
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a s`.
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// `a · b`.
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `a × b`.
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `a += b`.
pub fn add_to(a: &mut Vec3, b: Vec3) {
    a[0] += b[0];
    a[1] += b[1];
    a[2] += b[2];
}

/// |v|.
pub fn norm(v: Vec3) -> f64 {
    dot(v, v).sqrt()
}

/// |a − b|.
pub fn dist(a: Vec3, b: Vec3) -> f64 {
    norm(sub(a, b))
}

/// v / |v| (each component divided by the norm; not finite for a zero vector).
pub fn normalize(v: Vec3) -> Vec3 {
    let n = norm(v);
    [v[0] / n, v[1] / n, v[2] / n]
}

/// |v| and v/|v| (zero for a zero vector: a zero norm contributes 0, §13).
pub fn norm_unit(v: Vec3) -> (f64, Vec3) {
    let len = norm(v);
    if len > 0.0 {
        (len, scale(v, 1.0 / len))
    } else {
        (0.0, [0.0; 3])
    }
}
