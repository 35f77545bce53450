//! Generated nets: the paper's element counts and the family's, the generator's errors, and
//! nets finer than the family's that form-find and deploy.

use meshdeploy_model::net::{
    EquilibriumSolver, GenerateSpec, NetFile, NetTruss, RestLengths, SolverOptions, generate,
    generate_form_found,
};
use meshdeploy_model::truss::Truss;

use super::common::{full_curve, paper_truss};

fn counts(file: &NetFile) -> [usize; 3] {
    ["front", "rear", "tie"].map(|g| file.elements.iter().filter(|e| e.group == g).count())
}

fn geom(t: &Truss) -> NetTruss {
    NetTruss {
        bays: t.bays(),
        batten_length: t.r1(),
        longeron_length: t.r2(),
    }
}

#[test]
fn generator_reproduces_the_paper_counts_and_the_family() {
    let t18 = paper_truss(18);
    let f = generate(&geom(&t18), &GenerateSpec::paper(18)).unwrap();
    assert_eq!(counts(&f), [72, 72, 19]);
    assert_eq!(f.elements.len(), 163);
    assert_eq!(f.nodes.len(), 2 * 18 + 2 * 19);
    let t12 = paper_truss(12);
    let f = generate(&geom(&t12), &GenerateSpec::paper(12)).unwrap();
    assert_eq!(counts(&f), [30, 30, 7]);
    // The family: bays = 6 (R+1), 3(R+1)(3R+4) - 6(R+1) lattice edges per net, one tie per
    // free node 3R(R+1)+1.
    for r in [3usize, 4] {
        let t = paper_truss(6 * (r + 1));
        let mut spec = GenerateSpec::paper(6 * (r + 1));
        spec.rings = r;
        let f = generate(&geom(&t), &spec).unwrap();
        let edges = 3 * (r + 1) * (3 * r + 4) - 6 * (r + 1);
        assert_eq!(counts(&f), [edges, edges, 3 * r * (r + 1) + 1]);
    }
    // Too few rings for the batten ends: a clear error on `rings`.
    let mut spec = GenerateSpec::paper(18);
    spec.rings = 1;
    let e = generate(&geom(&t18), &spec).unwrap_err();
    assert_eq!(e.path, "rings");
    // Nets that would touch.
    let mut spec = GenerateSpec::paper(18);
    spec.rear_depth = Some(0.7);
    assert_eq!(generate(&geom(&t18), &spec).unwrap_err().path, "rear_depth");
    let mut spec = GenerateSpec::paper(18);
    spec.focal_length = 0.5;
    assert_eq!(
        generate(&geom(&t18), &spec).unwrap_err().path,
        "focal_length"
    );
}

/// Finer nets than the paper's family on a given truss (more rings than `bays / 6 - 1`):
/// the rim lattice nodes fan into the nearest batten ends. Each net keeps the hexagonal
/// lattice of its free nodes (`3R(3R+1)` edges among `3R(R+1)+1` nodes, one tie each),
/// every batten end is reached, at most the `6(2R+1)` lattice edges from ring R to the rim
/// join it (duplicates merged), and the net form-finds and solves over the deployment as
/// the family's do. (12 bays with 3 rings and 18 with 5 have twice as many rim nodes as
/// batten ends; they form-find to a compressed front element when the halfway rim nodes
/// are always rounded up.)
#[test]
fn finer_nets_than_the_family_form_find_and_deploy() {
    for (bays, rings) in [(12, 2), (12, 3), (18, 5)] {
        let t = paper_truss(bays);
        let mut spec = GenerateSpec::paper(bays);
        spec.rings = rings;
        let (file, report) = generate_form_found(&t, &spec).unwrap();
        let free = 3 * rings * (rings + 1) + 1;
        let attached: std::collections::HashMap<u64, usize> = file
            .nodes
            .iter()
            .filter_map(|n| n.attach.as_ref().map(|a| (n.id, a.batten)))
            .collect();
        for group in ["front", "rear"] {
            let els: Vec<_> = file.elements.iter().filter(|e| e.group == group).collect();
            let to_rim: Vec<_> = els
                .iter()
                .filter(|e| e.nodes.iter().any(|id| attached.contains_key(id)))
                .collect();
            assert_eq!(
                els.len() - to_rim.len(),
                3 * rings * (3 * rings + 1),
                "{bays}/{rings}"
            );
            assert!(
                to_rim.len() <= 6 * (2 * rings + 1),
                "{bays}/{rings} {group}"
            );
            let battens: std::collections::HashSet<usize> = to_rim
                .iter()
                .flat_map(|e| e.nodes.iter().filter_map(|id| attached.get(id).copied()))
                .collect();
            assert_eq!(
                battens.len(),
                bays,
                "{bays}/{rings} {group}: every batten end"
            );
        }
        let ties = file.elements.iter().filter(|e| e.group == "tie").count();
        assert_eq!(ties, free);
        assert!(report.front_rms.unwrap() <= 1e-9, "{report:?}");
        assert!(
            report.groups.iter().all(|g| g.min_tension > 0.0),
            "{report:?}"
        );
        assert!(report.solve_max_displacement <= 1e-9);
        let net = file.compile(bays, RestLengths::Required).unwrap();
        let mut solver = EquilibriumSolver::new(&net, &t, SolverOptions::default()).unwrap();
        let mut x: Vec<f64> = net
            .free_positions
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        let curve = full_curve(&mut solver, &mut x);
        let (peak, _, _) = curve.peak_tension().unwrap();
        assert!(
            curve
                .points
                .iter()
                .all(|p| p.state.max_residual <= 1e-10 * peak),
            "{bays}/{rings}"
        );
        assert_eq!(
            curve.points[0].state.energy, 0.0,
            "{bays}/{rings}: slack at 1 deg"
        );
        assert!(curve.onset_angle().unwrap() < curve.fully_taut_angle().unwrap());
    }
}

/// FNV-1a (64 bit) of `text`: a fingerprint of a net's JSON, whose numbers are in
/// shortest round-trip form (so equal fingerprints mean bit-equal numbers).
fn fingerprint(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The paper's 12- and 18-bay nets, generated and form-found with every variation left at
/// its default, are bit for bit the nets of the generator before the variations (the
/// fingerprints of their JSON were taken from that generator).
#[test]
fn default_variations_generate_the_same_nets_bit_for_bit() {
    let mut prints = Vec::new();
    for bays in [12, 18] {
        let t = paper_truss(bays);
        let spec = GenerateSpec::paper(bays);
        let plain = generate(&geom(&t), &spec).unwrap();
        let (found, _) = generate_form_found(&t, &spec).unwrap();
        for file in [plain, found] {
            prints.push(fingerprint(&serde_json::to_string(&file).unwrap()));
        }
    }
    let pinned: [u64; 4] = [
        0xea81_bded_4460_cd31,
        0x4bbd_1cfa_bf98_e4de,
        0xbf31_e6f8_215d_75f0,
        0xf7ea_4a69_27b1_2721,
    ];
    assert_eq!(prints, pinned, "{prints:x?}");
}
