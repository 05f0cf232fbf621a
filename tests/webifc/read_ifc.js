// Reads an IFC file with web-ifc (an IFC reader independent of ifcopenshell) and prints JSON:
//   psets:  [{guid, entity, name, props: {PropName: [MEASURE_TYPE, value]}}]
//   meshes: {guid: triangle count}
//   colours: {guid: [r, g, b, a]} (the surface style web-ifc gives the element's first geometry)
// Usage: node read_ifc.js model.ifc
const WebIFC = require("web-ifc");
const fs = require("fs");

function valueOf(v) {
  if (v === null || v === undefined) return null;
  if (v._representationValue !== undefined) return v._representationValue;
  return v.value;
}

(async () => {
  const api = new WebIFC.IfcAPI();
  await api.Init();
  const model = api.OpenModel(new Uint8Array(fs.readFileSync(process.argv[2])));
  const out = { psets: [], meshes: {}, colours: {} };
  const rels = api.GetLineIDsWithType(model, WebIFC.IFCRELDEFINESBYPROPERTIES);
  for (let i = 0; i < rels.size(); i++) {
    const rel = api.GetLine(model, rels.get(i), false);
    const pset = api.GetLine(model, rel.RelatingPropertyDefinition.value, true);
    if (!pset.HasProperties) continue; // quantity sets
    const props = {};
    for (const p of pset.HasProperties) {
      const nv = p.NominalValue;
      props[p.Name.value] = nv ? [nv.name, valueOf(nv)] : [null, null];
    }
    for (const obj of rel.RelatedObjects) {
      const el = api.GetLine(model, obj.value, false);
      out.psets.push({ guid: el.GlobalId.value, entity: api.GetNameFromTypeCode(el.type), name: pset.Name.value, props });
    }
  }
  api.StreamAllMeshes(model, (mesh) => {
    const el = api.GetLine(model, mesh.expressID, false);
    let triangles = 0;
    for (let g = 0; g < mesh.geometries.size(); g++) {
      const geom = api.GetGeometry(model, mesh.geometries.get(g).geometryExpressID);
      triangles += geom.GetIndexDataSize() / 3;
      geom.delete();
    }
    out.meshes[el.GlobalId.value] = triangles;
    const c = mesh.geometries.get(0).color;
    out.colours[el.GlobalId.value] = [c.x, c.y, c.z, c.w];
  });
  api.CloseModel(model);
  process.stdout.write(JSON.stringify(out));
})().catch((e) => { console.error(e); process.exit(1); });
