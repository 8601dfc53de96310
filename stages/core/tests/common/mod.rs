//! Helpers shared by the dhcal-core integration tests.

/// Small deterministic generator so the tests need no extra crate.
pub struct Lcg(pub u64);

impl Lcg {
    /// Uniform in [0, 1).
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

#[allow(dead_code)]
/// A robot of `links` placed off the origin with a tool offset, so that base and tool
/// parameters are exercised too.
pub fn random_placed(
    name: &str,
    convention: dhcal_core::Convention,
    links: Vec<dhcal_core::Link>,
) -> dhcal_core::Robot {
    dhcal_core::Robot {
        name: name.into(),
        convention,
        links,
        base_xyz: nalgebra::Vector3::new(0.3, -0.2, 0.1),
        base_rpy: nalgebra::Vector3::new(0.2, -0.4, 1.1),
        tool: nalgebra::Vector3::new(0.02, -0.03, 0.12),
        has_base: true,
        has_tool: true,
        extra: Default::default(),
    }
}

/// The paper's nominal arm (Table 2), from the test fixture.
#[allow(dead_code)]
pub fn paper_robot() -> dhcal_core::Robot {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/paper.robot.json");
    dhcal_core::artefact::read_robot(&path).unwrap()
}
