//! Helpers shared by the dhcal-core integration tests (the generator and the paper arm are the
//! test kit's, `dhcal-testkit`).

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
